"""``prism-rl quickstart``: a trained result first, then the whole pipeline from scratch as a wiring demo.

Part 1, **shipped checkpoints** (a real Table 2, in minutes): the trained ``height`` and ``prism``
policies in ``docs/results/checkpoints/`` (three training seeds each; ``prism`` reads the phase-1
encoder shipped beside them) play the same fixed evaluation scenarios in all five settings, with a
video per policy and setting; ``prism-report`` turns the records into Table 2, printed with where the
checkpoints come from (frames trained, seeds). The checkpoints are the source repository's
(``shipped.checkpoints``): an installed package holds none, so there part 1 says in one line where
to get them and the wiring demo runs alone::

    python -m prism_rl.eval.cli -m variant=height seed=0,1,2 env=<5 settings> \\
        checkpoint_template=docs/results/checkpoints/'${variant}_seed${seed}.pt' ...          (prism-eval)
    python -m prism_rl.eval.cli -m variant=prism ... encoder_checkpoint=docs/results/checkpoints/encoder.pt
    python -m prism_rl.eval.report <out>/shipped --no-curves --ci-method t                     (prism-report)

Part 2, **wiring demo** (tiny budgets, not a result): dataset -> encoder -> ``height`` and ``prism``
policies trained from scratch -> evaluation -> report, each stage the project's own entry point::

    python -m prism_rl.train.encoder objective=full data.build_if_missing=true ...   (prism-train-encoder)
    python -m prism_rl.train.ppo -m policy=height,prism encoder.checkpoint=...    (prism-train)
    python -m prism_rl.eval.cli -m variant=height,prism env=train ...                 (prism-eval)
    python -m prism_rl.eval.report <out>/demo/eval --runs <out>/demo/policy          (prism-report)

Its policies are trained far too briefly to learn, so its table is only written to a file, labelled
as a wiring demo, never printed as a comparison.

Every stage runs as a subprocess whose whole output goes to ``<out>/logs/``; the terminal gets its
progress (the stages' tqdm bars: frames / episodes / steps, rate, ETA), one line at least every
``progress_seconds``. Budgets: :class:`QuickstartConfig`, mirrored by ``conf/quickstart/default.yaml``
(``conf/quickstart/smoke.yaml``: ``--smoke``); any field can be overridden as ``key=value``.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import re
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, TextIO

from prism_rl import checkout_root, config_dir
from prism_rl.eval.config import CHECKPOINT_VARIANTS, CI_METHODS, check
from prism_rl.validation import Checker, from_mapping

__all__ = ["ShippedConfig", "DemoConfig", "QuickstartConfig", "load_config", "Stage", "shipped_stages",
           "demo_stages", "run_stage", "run_quickstart", "main"]



def project_root() -> Path:
    """Where the quickstart's relative paths (``shipped.checkpoints``, ``shipped.reference``) resolve: the
    source checkout prism_rl runs from (its ``docs/`` holds the published results), else the current directory."""
    return checkout_root() or Path.cwd()


def _settings() -> list[str]:
    from prism_rl.sim import SETTINGS

    return list(SETTINGS)


@dataclass
class ShippedConfig:
    """Part 1: the trained checkpoints that ship with the repository.

    Attributes:
        enabled: run part 1.
        checkpoints: folder of ``<variant>_seed<seed>.pt`` (relative paths: to :func:`project_root`, the
            source checkout or else the current directory); ``auto``: the regime's published results,
            ``docs/results/checkpoints`` in the default regime, ``docs/results_<regime>/checkpoints``
            in another. An installed package ships none: ``auto`` without that folder skips part 1
            with one line saying where to get them; an explicit folder that is not there is refused.
        encoder: the phase-1 encoder the ``prism`` checkpoints read (relative: to ``checkpoints``).
        variants: policies to evaluate (each needs its checkpoints).
        seeds: training seeds to evaluate (the intervals are across them).
        episodes: fixed evaluation scenarios per setting; every policy and seed plays the same ones
            (docs/results: 500).
        num_envs: envs stepped together per evaluation job.
        render_seed: the seed whose jobs also write a video (one per policy and setting).
        ci_method: ``t`` (Student-t across the training seeds, docs/results' choice for claims) or
            ``hierarchical`` (bootstrap).
        bootstrap: replicates for the intervals that bootstrap.
        reference: the published Table 2 of the same checkpoints (``table2.csv`` of ``prism-report``;
            relative: to :func:`project_root`) whose success rates are printed beside this run's, so
            the few episodes here are read against 500 per seed; ``auto``: the regime's
            (``docs/results[_<regime>]/t_interval/table2.csv``); null, empty or missing: not printed.
    """

    enabled: bool = True
    checkpoints: str = "auto"
    encoder: str = "encoder.pt"
    variants: tuple[str, ...] = ("height", "prism")
    seeds: tuple[int, ...] = (0, 1, 2)
    episodes: int = 16
    num_envs: int = 8
    render_seed: int = 0
    ci_method: str = "t"
    bootstrap: int = 2000
    reference: str | None = "auto"

    def __post_init__(self) -> None:
        self._auto_checkpoints = self.checkpoints == "auto"
        self._auto_reference = self.reference == "auto"
        self.validate()

    def validate(self, prefix: str = "shipped.") -> None:
        c = Checker(self, prefix).types()
        c.require(len(self.variants) >= 1 and all(v in CHECKPOINT_VARIANTS for v in self.variants), "variants",
                  f"must be a non-empty list of {', '.join(CHECKPOINT_VARIANTS)}")
        c.require(len(self.seeds) >= 1 and all(s >= 0 for s in self.seeds), "seeds",
                  "must be a non-empty list of integers >= 0")
        c.at_least("episodes", 1)
        c.at_least("num_envs", 1)
        c.at_least("bootstrap", 2)
        c.nonnegative("render_seed")
        c.one_of("ci_method", CI_METHODS)
        c.done()

    def resolve_auto(self, regime: str) -> None:
        """Replace ``auto`` by ``regime``'s published results (``docs/results[_<regime>]/...``)."""
        from prism_rl import regime_tag

        results = f"docs/{regime_tag('results', regime)}"
        if self.checkpoints == "auto":
            self.checkpoints = f"{results}/checkpoints"
        if self.reference == "auto":
            self.reference = f"{results}/t_interval/table2.csv"

    def checkpoint_dir(self) -> Path:
        self.resolve_auto("default")  # a ShippedConfig on its own: the default regime's
        path = Path(self.checkpoints).expanduser()
        return path if path.is_absolute() else project_root() / path

    def reference_path(self) -> Path | None:
        self.resolve_auto("default")
        if not self.reference:
            return None
        path = Path(self.reference).expanduser()
        return path if path.is_absolute() else project_root() / path

    def encoder_path(self) -> Path:
        path = Path(self.encoder)
        return path if path.is_absolute() else self.checkpoint_dir() / path

    def not_published(self) -> str | None:
        """With ``checkpoints: auto`` and no such folder (an installed package): the one line saying where
        to get the checkpoints; else None (an explicit folder is checked by :meth:`check_files`)."""
        folder = self.checkpoint_dir()
        if not self._auto_checkpoints or folder.is_dir():
            return None
        published = Path(self.checkpoints)
        return (f"[quickstart] part 1 skipped: no trained checkpoints at {folder} (shipped.checkpoints=auto: "
                f"{published} of a source checkout; an installed package holds none); get {published}/ from the "
                "prism-rl repository and pass shipped.checkpoints=<that folder> to run it")

    def check_files(self) -> None:
        """Every checkpoint it will read exists (before any work), else a message saying where it looked."""
        folder = self.checkpoint_dir()
        check(folder.is_dir(), f"shipped.checkpoints={self.checkpoints!r}: {folder} is not a folder (expected a folder "
                               "of <variant>_seed<seed>.pt and encoder.pt, such as a source checkout's "
                               "docs/results/checkpoints; or shipped.enabled=false)")
        missing = [str(self.checkpoint_dir() / f"{v}_seed{s}.pt") for v in self.variants for s in self.seeds
                   if not (self.checkpoint_dir() / f"{v}_seed{s}.pt").is_file()]
        if "prism" in self.variants and not self.encoder_path().is_file():
            missing.append(str(self.encoder_path()))
        check(not missing, f"shipped checkpoints missing: {', '.join(missing)} (each regime's ship in a source "
                           "checkout's docs/results[_<regime>]/checkpoints/ once trained; set "
                           "shipped.checkpoints=<folder> or shipped.enabled=false)")


@dataclass
class DemoConfig:
    """Part 2: the pipeline from scratch at budgets that only check the wiring.

    Attributes:
        enabled: run part 2.
        seed: the one training seed (encoder and policies).
        dataset_samples: phase-1 targets (the paper: 1e5).
        encoder_epochs, encoder_d_model: phase-1 epochs and encoder width (the default config: 10, 64).
        policy_frames: PPO frames per policy (docs/results: 2e6, the paper: 2e8).
        policy_envs: PPO envs (``ppo.num_envs``); ``policy_rollout``: steps per env per update;
            ``policy_minibatches``: ``ppo.minibatches`` (must divide ``policy_envs``).
        train_eval_episodes: held-out episodes of the trainer's evaluation at the end of training
            (``eval.episodes``; the default config: 32).
        eval_settings: the settings the demo's policies are evaluated in (part 1 covers all five).
        eval_episodes: evaluation episodes per setting; ``eval_envs``: envs per evaluation job.
        render: a video per policy and setting.
        bootstrap: replicates of the report's intervals.
    """

    enabled: bool = True
    seed: int = 0
    dataset_samples: int = 1000
    encoder_epochs: int = 1
    encoder_d_model: int = 32
    policy_frames: int = 4096
    policy_envs: int = 16
    policy_rollout: int = 64
    policy_minibatches: int = 8
    train_eval_episodes: int = 4
    eval_settings: tuple[str, ...] = ("train",)
    eval_episodes: int = 2
    eval_envs: int = 2
    render: bool = False
    bootstrap: int = 200

    def __post_init__(self) -> None:
        self.validate()

    def validate(self, prefix: str = "demo.") -> None:
        c = Checker(self, prefix).types()
        c.nonnegative("seed")
        for name in ("dataset_samples", "encoder_epochs", "encoder_d_model", "policy_frames", "policy_envs",
                     "policy_rollout", "policy_minibatches", "train_eval_episodes", "eval_episodes", "eval_envs"):
            c.at_least(name, 1)
        c.require(self.policy_minibatches < 1 or self.policy_envs % self.policy_minibatches == 0,
                  "policy_minibatches", f"must divide {prefix}policy_envs={self.policy_envs} (PPO minibatches are "
                  "whole env sequences)")
        c.at_least("bootstrap", 2)
        c.require(len(self.eval_settings) >= 1 and set(self.eval_settings) <= set(_settings()), "eval_settings",
                  f"must be a non-empty list of {', '.join(_settings())}")
        c.done()


@dataclass
class QuickstartConfig:
    """Everything ``prism-rl quickstart`` reads (``conf/quickstart/default.yaml``).

    Attributes:
        regime: the simulator regime of every stage (:data:`prism_rl.sim.REGIMES`: ``default`` |
            ``paper``), passed on as ``regime=<name>`` to dataset, encoder, training, evaluation and
            report; part 1 reads that regime's published checkpoints (``shipped.checkpoints=auto``).
        out: root directory of every artefact (``shipped/``, ``demo/``, ``logs/``).
        progress_seconds: the terminal gets a progress line at least this often while a stage runs
            (also the stages' tqdm update interval).
        workers: part 1's evaluation stages running side by side (one process each; 2 uses both
            cores of a 2-core machine); part 2's stages depend on each other and run in turn.
        shipped, demo: the two parts, see their classes.
    """

    regime: str = "default"
    out: str = "outputs/quickstart"
    progress_seconds: float = 5.0
    workers: int = 2
    shipped: ShippedConfig = field(default_factory=ShippedConfig)
    demo: DemoConfig = field(default_factory=DemoConfig)

    def __post_init__(self) -> None:
        for name, klass in (("shipped", ShippedConfig), ("demo", DemoConfig)):
            value = getattr(self, name)
            if not isinstance(value, klass):
                check(isinstance(value, Mapping), f"{name}={value!r} must be a mapping of {klass.__name__} fields")
                setattr(self, name, from_mapping(klass, value, name + "."))
        from prism_rl.sim import REGIMES

        c = Checker(self).types(skip=("shipped", "demo"))
        c.one_of("regime", tuple(REGIMES))
        c.require(self.out.strip() != "", "out", "must be a non-empty path")
        c.positive("progress_seconds")
        c.at_least("workers", 1)
        if not (self.shipped.enabled or self.demo.enabled):
            c.fail("demo.enabled", "and shipped.enabled=False: nothing to run", False)
        c.done()
        self.shipped.resolve_auto(self.regime)


def load_config(budget: str = "default", overrides: Sequence[str] = ()) -> QuickstartConfig:
    """``conf/quickstart/default.yaml``, then ``conf/quickstart/<budget>.yaml`` over it, then
    ``key=value`` overrides (``demo.policy_frames=50000``); validated before any work."""
    from omegaconf import OmegaConf

    folder = config_dir() / "quickstart"
    budgets = sorted(p.stem for p in folder.glob("*.yaml"))
    check(budget in budgets, f"budget={budget!r} unknown; allowed: {', '.join(budgets)}")
    merged = OmegaConf.load(folder / "default.yaml")
    if budget != "default":
        merged = OmegaConf.merge(merged, OmegaConf.load(folder / f"{budget}.yaml"))
    for item in overrides:
        check("=" in item, f"override {item!r} must be key=value (e.g. demo.policy_frames=50000)")
        try:
            OmegaConf.from_dotlist([item])
        except Exception as err:  # a malformed value, e.g. an unclosed list
            reason = str(err).strip().splitlines()
            raise ValueError(f"override {item!r}: its value is not valid YAML "
                             f"({reason[0] if reason else type(err).__name__}; e.g. shipped.seeds=[0,1])") from None
    merged = OmegaConf.merge(merged, OmegaConf.from_dotlist(list(overrides)))
    return from_mapping(QuickstartConfig, OmegaConf.to_container(merged, resolve=True), "quickstart")


# ===================================================================================== stages
@dataclass
class Stage:
    """One subprocess: ``name`` for the terminal, ``argv``, ``log`` (its whole output)."""

    name: str
    argv: list
    log: Path


def _eval_argv(variants: str, seeds: Sequence[int], settings: Sequence[str], common: Sequence[str]) -> list[str]:
    return [sys.executable, "-m", "prism_rl.eval.cli", "-m", f"variant={variants}",
            "seed=" + ",".join(str(s) for s in seeds), "env=" + ",".join(settings), *common]


def shipped_stages(cfg: QuickstartConfig) -> list[Stage]:
    """Part 1: per variant, the render seed's jobs (with videos), the other seeds, then the report."""
    sc, out = cfg.shipped, Path(cfg.out).resolve()
    logs = out / "logs"
    template = str(sc.checkpoint_dir() / "${variant}_seed${seed}.pt")
    stages = []
    for variant in sc.variants:
        common = [f"checkpoint_template={template}", f"episodes={sc.episodes}", f"num_envs={sc.num_envs}",
                  f"outputs={out}", "sweep_name=shipped", f"regime={cfg.regime}"]
        if variant == "prism":
            common.append(f"encoder_checkpoint={sc.encoder_path()}")
        with_video = [s for s in sc.seeds if s == sc.render_seed]
        others = [s for s in sc.seeds if s != sc.render_seed]
        if with_video:
            stages.append(Stage(f"shipped {variant}, seed {sc.render_seed}, 5 settings + videos",
                                _eval_argv(variant, with_video, _settings(), [*common, "render=true"]),
                                logs / f"shipped_{variant}_videos.log"))
        if others:
            stages.append(Stage(f"shipped {variant}, seeds {', '.join(map(str, others))}, 5 settings",
                                _eval_argv(variant, others, _settings(), common), logs / f"shipped_{variant}.log"))
    stages.append(Stage("shipped report (Table 2)", [
        sys.executable, "-m", "prism_rl.eval.report", str(out / "shipped"), "--no-curves", "--regime", cfg.regime,
        "--ci-method", sc.ci_method, "--bootstrap", str(sc.bootstrap)], logs / "shipped_report.log"))
    return stages


def demo_stages(cfg: QuickstartConfig) -> list[Stage]:
    """Part 2: dataset + encoder, policies, evaluation, report, all under ``<out>/demo``."""
    dc, out = cfg.demo, Path(cfg.out).resolve()
    demo, logs, py = out / "demo", out / "logs", sys.executable
    encoder_dir, policy_dir = demo / "encoder", demo / "policy"
    return [
        Stage("demo dataset + encoder", [
            py, "-m", "prism_rl.train.encoder", "objective=full", f"regime={cfg.regime}", f"seed={dc.seed}",
            f"epochs={dc.encoder_epochs}",
            "data.build_if_missing=true", f"data.path={demo / 'datasets' / 'interactions'}",
            f"data.num_samples={dc.dataset_samples}", f"encoder.d_model={dc.encoder_d_model}",
            f"hydra.run.dir={encoder_dir}"], logs / "demo_1_encoder.log"),
        Stage("demo policies (height, prism)", [
            py, "-m", "prism_rl.train.ppo", "-m", "policy=height,prism", f"regime={cfg.regime}", f"seed={dc.seed}",
            f"total_frames={dc.policy_frames}", f"ppo.num_envs={dc.policy_envs}", f"ppo.rollout_steps={dc.policy_rollout}",
            f"ppo.minibatches={dc.policy_minibatches}",
            f"eval.episodes={dc.train_eval_episodes}", f"encoder.checkpoint={encoder_dir / 'checkpoint_best.pt'}",
            f"hydra.sweep.dir={policy_dir}"],
            logs / "demo_2_policies.log"),
        Stage(f"demo evaluation ({', '.join(dc.eval_settings)})", _eval_argv("height,prism", [dc.seed], dc.eval_settings, [
            f"episodes={dc.eval_episodes}", f"num_envs={dc.eval_envs}", f"train_dir={policy_dir}",
            f"render={str(dc.render).lower()}", f"outputs={demo}", "sweep_name=eval", f"regime={cfg.regime}"]),
            logs / "demo_3_eval.log"),
        Stage("demo report", [py, "-m", "prism_rl.eval.report", str(demo / "eval"), "--runs", str(policy_dir),
                              "--regime", cfg.regime, "--bootstrap", str(dc.bootstrap)], logs / "demo_4_report.log"),
    ]


# =================================================================================== progress
#: a tqdm status fragment (its elapsed-time bracket: "[00:12<00:30, ..." or "[00:12, ...")
_BAR = re.compile(r"\[\d+:\d\d(?::\d\d)?[<,\]]")
#: lines worth showing as they come: Hydra's job announcements and the project's own summaries
_MILESTONE = re.compile(r"\[HYDRA\]|^\[prism-")
_LOG_STAMP = re.compile(r"^\[\d{4}-\d\d-\d\d [\d:,.]+\]")  # the timestamp Hydra's log lines start with


def run_stage(stage: Stage, *, label: str, stream: TextIO, every: float, cwd: Path | None = None) -> None:
    """Run ``stage``, writing its whole output to ``stage.log`` and relaying its progress to ``stream``.

    The child's tqdm bars update every ``every`` seconds (``TQDM_MININTERVAL``); the latest bar status
    and every milestone line (``[HYDRA] ...``, ``[prism-...] ...``) are printed as they come, and a
    heartbeat with the elapsed time when nothing else was shown for ``every`` seconds.

    Raises:
        RuntimeError: the stage failed; the message has its exit code, log path and the log's tail.
    """
    stage.log.parent.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, TQDM_MININTERVAL=str(every), PYTHONUNBUFFERED="1")
    t0 = last_shown = time.monotonic()

    def show(text: str) -> None:
        nonlocal last_shown
        print(f"[quickstart {label}] {text}", file=stream, flush=True)
        last_shown = time.monotonic()

    with open(stage.log, "wb") as log:
        log.write((" ".join(map(str, stage.argv)) + "\n\n").encode())
        log.flush()
        proc = subprocess.Popen(stage.argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=cwd, env=env)
        chunks: queue.Queue = queue.Queue()

        def pump() -> None:
            while chunk := proc.stdout.read1(65536):
                chunks.put(chunk)
            chunks.put(None)

        reader = threading.Thread(target=pump, daemon=True)
        reader.start()
        pending, tail = "", b""
        while True:
            try:
                chunk = chunks.get(timeout=every)
            except queue.Empty:
                chunk = b""
            if chunk is None:
                break
            log.write(chunk)
            log.flush()
            *parts, tail = re.split(rb"[\r\n]", tail + chunk)
            for part in parts:
                text = part.decode(errors="replace").strip()
                if _MILESTONE.search(text):
                    show(_LOG_STAMP.sub("", text))
                elif _BAR.search(text):
                    pending = text
            if time.monotonic() - last_shown >= every:
                show(pending or f"running, {time.monotonic() - t0:.0f} s (log: {stage.log})")
                pending = ""
        code = proc.wait()
        reader.join()
    if code != 0:
        lines = stage.log.read_text(errors="replace").replace("\r", "\n").splitlines()
        tail_text = "\n".join(line for line in lines if line.strip())[-3000:]
        raise RuntimeError(f"quickstart stage '{stage.name}' failed (exit {code}); command and log: {stage.log}\n{tail_text}")
    show(f"done in {time.monotonic() - t0:.0f} s")


def _shown(path: Path) -> str:
    """``path`` relative to :func:`project_root` when inside it (as a newcomer would type it)."""
    try:
        return str(path.resolve().relative_to(project_root()))
    except ValueError:
        return str(path)


def shipped_provenance(cfg: QuickstartConfig) -> str:
    """Where the evaluated checkpoints come from, read from the evaluation jobs' ``summary.json``
    (frames trained, training setting, seeds) and what was evaluated here."""
    sc, sweep = cfg.shipped, Path(cfg.out).resolve() / "shipped"
    by_variant: dict[str, list[dict[str, Any]]] = {}
    for path in sorted(sweep.glob("*/summary.json")):
        summary = json.loads(path.read_text())
        by_variant.setdefault(str(summary["policy"]), []).append(summary)
    lines = ["TABLE 2 FROM THE SHIPPED TRAINED CHECKPOINTS (not trained here):"]
    for variant in sc.variants:
        jobs = by_variant.get(variant, [])
        seeds = sorted({int(j["seed"]) for j in jobs})
        frames = sorted({int(j["policy_info"]["frames"]) for j in jobs})
        trained_in = sorted({str(j["policy_info"].get("train_setting")) for j in jobs})
        line = (f"  {variant:6s} {_shown(sc.checkpoint_dir())}/{variant}_seed{{{','.join(map(str, seeds))}}}.pt: "
                f"{' / '.join(f'{f:,}' for f in frames)} PPO frames each, trained in '{', '.join(trained_in)}', "
                f"training seeds {', '.join(map(str, seeds))}")
        if variant == "prism":
            line += f"; phase-1 encoder {_shown(sc.encoder_path())}"
        lines.append(line)
    n_seeds = len(sc.seeds)
    lines.append(f"  Evaluated here: {sc.episodes} fixed scenarios per setting, the same for every policy and seed "
                 f"({sc.episodes * n_seeds} paired episodes per setting and policy, "
                 f"{len(_settings()) * sc.episodes * n_seeds} over the {len(_settings())} settings); intervals: {'Student-t across the training seeds (logit scale for rates, inside [0, 1])' if sc.ci_method == 't' else 'bootstrap'}.")
    published = _shown(sc.checkpoint_dir().parent)
    lines.append(f"  {published}/ evaluates the same checkpoints on 500 scenarios per setting and seed "
                 f"({published}/README.md: what they show and how they were trained).")
    return "\n".join(lines)


def success_comparison(cfg: QuickstartConfig) -> str | None:
    """This run's success rates beside the reference table's (``shipped.reference``), per setting:
    ``height``, ``prism`` and the paired difference with its interval. None without a reference."""
    import csv

    ref = cfg.shipped.reference_path()
    here = Path(cfg.out).resolve() / "shipped" / "report" / "table2.csv"
    if ref is None or not ref.is_file() or not here.is_file():
        return None

    def cells(path: Path) -> dict[tuple[str, str], dict[str, str]]:
        with open(path, newline="") as f:
            return {(row["setting"], row["method"]): row for row in csv.DictReader(f)}

    def fmt(row: dict[str, str] | None, interval: bool) -> str:
        if row is None:
            return "-"
        text = f"{float(row['success']):+.2f}" if interval else f"{float(row['success']):.2f}"
        if interval:
            text += f" [{float(row['success_low']):+.2f}, {float(row['success_high']):+.2f}]"
        return f"{text} ({row['seeds']} x {row['episodes']})"

    mine, theirs = cells(here), cells(ref)
    lines = [f"Success here vs {_shown(ref)} (the same checkpoints on more scenarios):", "",
             "| setting | HEIGHT here | HEIGHT there | PRISM here | PRISM there | Δ PRISM − HEIGHT here | there |",
             "|---|---|---|---|---|---|---|"]
    for setting in dict.fromkeys(key[0] for key in mine):
        lines.append(f"| {setting} | " + " | ".join(
            fmt(table.get((setting, method)), method == "prism - height")
            for method in ("height", "prism", "prism - height") for table in (mine, theirs)) + " |")
    return "\n".join(lines)


def _run_stages(stages: Sequence[Stage], labels: Sequence[str], stream: TextIO, every: float, workers: int) -> None:
    """:func:`run_stage` each stage, up to ``workers`` at once (in order); the first failure is raised
    once every started stage has ended."""
    from concurrent.futures import ThreadPoolExecutor

    def one(k: int) -> None:
        print(f"[quickstart {labels[k]}] {stages[k].name} ... (log: {stages[k].log})", file=stream, flush=True)
        run_stage(stages[k], label=labels[k], stream=stream, every=every)

    if workers == 1:
        for k in range(len(stages)):
            one(k)
        return
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(one, k) for k in range(len(stages))]
    errors = [f.exception() for f in futures if f.exception() is not None]
    if errors:
        raise errors[0]


#: the file that marks a directory as a quickstart's own output root
MARKER = ".prism-quickstart"


def check_out(cfg: QuickstartConfig) -> Path:
    """``cfg.out`` resolved, if the quickstart may write there: missing, an empty folder, or a
    previous quickstart's output root (:data:`MARKER`); nothing is created.

    Raises:
        FileExistsError: ``cfg.out`` exists, is not empty and was not made by the quickstart.
        NotADirectoryError: ``cfg.out`` (or a folder above it) is a file.
    """
    out = Path(cfg.out).expanduser().resolve()
    above = next((p for p in (out, *out.parents) if p.exists()), None)
    if above is not None and not above.is_dir():
        raise NotADirectoryError(f"out={cfg.out!r}: {above} is a file, not a folder; choose another --out")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise FileExistsError(f"out={cfg.out!r}: {out} exists, holds files and was not made by prism-rl quickstart "
                              f"(no {MARKER}); choose another --out")
    return out


def preflight(cfg: QuickstartConfig, stream: TextIO = sys.stdout) -> None:
    """Every check of what the run reads and writes, before anything is written: the output root
    (:func:`check_out`), the shipped checkpoints and encoder, and an explicit ``shipped.reference``
    (``auto``'s, when absent, is not printed). Without published checkpoints (``shipped.checkpoints:
    auto`` in an installed package) part 1 is switched off with one line saying where to get them.

    Raises:
        ValueError: a missing file or a config that leaves nothing to run, naming the field.
        FileExistsError, NotADirectoryError: from :func:`check_out`.
    """
    if cfg.shipped.enabled and (note := cfg.shipped.not_published()):
        check(cfg.demo.enabled, f"{note}; demo.enabled=false: nothing to run")
        print(note + "; running the wiring demo", file=stream, flush=True)
        cfg.shipped.enabled = False
    if cfg.shipped.enabled:
        cfg.shipped.check_files()
        ref = cfg.shipped.reference_path()
        if ref is not None and not cfg.shipped._auto_reference:
            check(ref.is_file(), f"shipped.reference={cfg.shipped.reference!r}: {ref} is not a file (expected a "
                                 "table2.csv of prism-report, such as docs/results/t_interval/table2.csv; or "
                                 "shipped.reference=null)")
    check_out(cfg)


def _prepare_out(cfg: QuickstartConfig, stream: TextIO) -> Path:
    """Create ``cfg.out``, or clear the parts about to rerun in a previous quickstart's output root.

    Each part starts afresh (no stale job of an earlier budget mixes into a table, no finished run
    blocks a new one), so its folder (``shipped/``, ``demo/``) and its logs are replaced; that is
    only done where :data:`MARKER` shows the quickstart made the directory.

    Raises:
        FileExistsError: ``cfg.out`` exists, is not empty and was not made by the quickstart.
    """
    out = check_out(cfg)
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text("output root of prism-rl quickstart: its shipped/, demo/ and logs/ are replaced on a rerun\n")
    for part, enabled in (("shipped", cfg.shipped.enabled), ("demo", cfg.demo.enabled)):
        old = out / part
        if enabled and old.exists():
            print(f"[quickstart] replacing the previous run's {old}", file=stream, flush=True)
            shutil.rmtree(old)
            for log in (out / "logs").glob(f"{part}_*.log"):
                log.unlink()
    return out


def run_quickstart(cfg: QuickstartConfig, *, stream: TextIO = sys.stdout) -> dict[str, Path]:
    """Run part 1 (printing its Table 2) and part 2, stopping at the first failed stage with its
    command and log; return where the artefacts are. Without published checkpoints (``shipped.checkpoints:
    auto`` in an installed package) part 1 is skipped with one line saying where to get them."""
    preflight(cfg, stream)
    out = _prepare_out(cfg, stream)
    t0 = time.monotonic()
    shipped = shipped_stages(cfg) if cfg.shipped.enabled else []
    demo = demo_stages(cfg) if cfg.demo.enabled else []
    labels = [f"{k + 1}/{len(shipped) + len(demo)}" for k in range(len(shipped) + len(demo))]
    where: dict[str, Path] = {}
    if shipped:
        # the evaluation stages are independent (separate job directories): side by side; the report after them
        _run_stages(shipped[:-1], labels, stream, cfg.progress_seconds, cfg.workers)
        _run_stages(shipped[-1:], labels[len(shipped) - 1:], stream, cfg.progress_seconds, 1)
        table = out / "shipped" / "report" / "table2.md"
        print("\n" + shipped_provenance(cfg) + "\n", file=stream)
        print(table.read_text(), file=stream, flush=True)
        comparison = success_comparison(cfg)
        if comparison:
            print(comparison + "\n", file=stream, flush=True)
        where |= {"shipped Table 2": table, "shipped videos": out / "shipped"}
    _run_stages(demo, labels[len(shipped):], stream, cfg.progress_seconds, 1)  # each stage needs the one before
    if cfg.demo.enabled:
        dc = cfg.demo
        where |= {"demo table (wiring demo, not a result)": out / "demo" / "eval" / "report" / "table2.md",
                  "demo learning curves": out / "demo" / "eval" / "report" / "learning_curves.png",
                  "demo encoder": out / "demo" / "encoder" / "checkpoint_best.pt",
                  "demo policies": out / "demo" / "policy"}
        print(f"\n[quickstart] WIRING DEMO, {dc.policy_frames:,} PPO frames per policy, NOT A RESULT: every stage "
              f"ran from scratch (dataset {dc.dataset_samples:,} samples, encoder {dc.encoder_epochs} epochs, "
              f"{dc.eval_episodes} episodes in {', '.join(dc.eval_settings)}). Policies this short have not learned, so their table "
              "is not printed as a comparison; the trained result is "
              + ("the shipped Table 2 above (docs/results/ for 500 episodes per seed)." if shipped else
                 "docs/results/ of the prism-rl repository (500 episodes per seed)."), file=stream)
    print(f"\n[quickstart] finished in {time.monotonic() - t0:.0f} s; files:", file=stream)
    where = {name: path for name, path in where.items() if path.exists()}
    for name, path in where.items():
        print(f"  {name:40s} {path}", file=stream)
    print(f"  (videos: {out}/*/*/videos/*.gif or {out}/shipped/*/videos/; TensorBoard: tensorboard --logdir {out}; "
          f"logs: {out / 'logs'})", file=stream, flush=True)
    return where


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="prism-rl quickstart", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("overrides", nargs="*", help="key=value overrides of conf/quickstart/default.yaml, "
                                                     "e.g. shipped.episodes=50 demo.enabled=false")
    parser.add_argument("--out", default=None, help="output root (default: conf/quickstart/default.yaml's out)")
    parser.add_argument("--smoke", action="store_true", help="conf/quickstart/smoke.yaml: tiny budgets, wiring only")
    parser.add_argument("--regime", default=None, help="every stage in this regime (same as regime=<name>; "
                                                       "default | paper, prism_rl.sim.REGIMES)")
    args = parser.parse_args(argv)
    overrides = (list(args.overrides) + ([f"out={args.out}"] if args.out else [])
                 + ([f"regime={args.regime}"] if args.regime else []))
    try:
        cfg = load_config("smoke" if args.smoke else "default", overrides)
        preflight(cfg)  # every file it reads and the output root, before anything is written
    except (ValueError, OSError) as err:
        parser.error(str(err))
    print("[quickstart] config: " + json.dumps(asdict(cfg)), flush=True)
    run_quickstart(cfg)


if __name__ == "__main__":
    main()
