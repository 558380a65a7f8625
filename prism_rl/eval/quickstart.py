"""The whole pipeline at small scale: ``python -m prism_rl.eval.quickstart [--out outputs/quickstart]``.

dataset -> encoder (phase 1, ``full`` objective) -> ``height`` and ``prism`` policies (PPO) ->
evaluation on all five settings (with a video per job) -> Table 2 and learning curves, all under
``--out``. Each stage is the project's own Hydra entry point run as a subprocess, driven only by
config overrides, so the quickstart does exactly what the documented commands do::

    python -m prism_rl.train.encoder objective=full data.build_if_missing=true ...   (prism-train-encoder)
    python -m prism_rl.train.ppo -m policy=height,prism encoder.checkpoint=...    (prism-train)
    python -m prism_rl.eval.cli -m variant=height,prism env=<5 settings> render=true  (prism-eval)
    prism-report <out>/eval --runs <out>/policy

The numbers it prints are a small-scale demonstration (budgets in :class:`QuickstartConfig`), not
the paper's results. ``--smoke`` shrinks every budget to check the wiring in a minute or two.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from prism_rl.eval.config import check

__all__ = ["QuickstartConfig", "SMOKE", "stage_commands", "run_quickstart", "main"]

SETTINGS_SWEEP = "train,less_crowded,more_crowded,less_constrained,more_constrained"


@dataclass
class QuickstartConfig:
    """Budgets of the small-scale pipeline.

    Attributes:
        out: root directory of every artefact.
        seed: the one training seed (policies and encoder).
        dataset_samples: phase-1 targets (the paper: 1e5).
        encoder_epochs: phase-1 epochs.
        encoder_d_model: encoder width (the default config: 64).
        policy_frames: PPO frames per policy (the paper: 2e8).
        policy_envs: PPO envs (``ppo.num_envs``); ``policy_rollout``: steps per env per update.
        eval_episodes: evaluation episodes per setting (the paper: 500).
        eval_envs: envs per evaluation job.
        bootstrap: replicates of the report's intervals.
    """

    out: str = "outputs/quickstart"
    seed: int = 0
    dataset_samples: int = 5000
    encoder_epochs: int = 3
    encoder_d_model: int = 64
    policy_frames: int = 150_000
    policy_envs: int = 32
    policy_rollout: int = 64
    eval_episodes: int = 100
    eval_envs: int = 50
    bootstrap: int = 1000

    def __post_init__(self) -> None:
        for name in ("dataset_samples", "encoder_epochs", "encoder_d_model", "policy_frames", "policy_envs",
                     "policy_rollout", "eval_episodes", "eval_envs", "bootstrap"):
            v = getattr(self, name)
            check(isinstance(v, int) and not isinstance(v, bool) and v >= 1, f"quickstart.{name}={v!r} must be an int >= 1")


#: Tiny budgets: checks that the stages connect (minutes), says nothing about learning.
SMOKE = dict(dataset_samples=300, encoder_epochs=1, encoder_d_model=16, policy_frames=256, policy_envs=4,
             policy_rollout=32, eval_episodes=4, eval_envs=4, bootstrap=100)


def stage_commands(cfg: QuickstartConfig) -> list[tuple[str, list[str]]]:
    """``(stage name, argv)`` of each stage, in order."""
    out = Path(cfg.out).resolve()
    py = sys.executable
    encoder_dir = out / "encoder"
    encoder_ckpt = encoder_dir / "checkpoint_best.pt"
    policy_dir = out / "policy"
    return [
        ("dataset + encoder", [
            py, "-m", "prism_rl.train.encoder", "objective=full", f"seed={cfg.seed}", f"epochs={cfg.encoder_epochs}",
            "progress=false", "data.build_if_missing=true", f"data.path={out / 'datasets' / 'interactions'}",
            f"data.num_samples={cfg.dataset_samples}", f"encoder.d_model={cfg.encoder_d_model}",
            f"hydra.run.dir={encoder_dir}"]),
        ("policies (height, prism)", [
            py, "-m", "prism_rl.train.ppo", "-m", "policy=height,prism", f"seed={cfg.seed}",
            f"total_frames={cfg.policy_frames}", f"ppo.num_envs={cfg.policy_envs}", f"ppo.rollout_steps={cfg.policy_rollout}",
            f"encoder.checkpoint={encoder_ckpt}", "progress=false", f"hydra.sweep.dir={policy_dir}"]),
        ("evaluation (5 settings, videos)", [
            py, "-m", "prism_rl.eval.cli", "-m", "variant=height,prism", f"seed={cfg.seed}", f"env={SETTINGS_SWEEP}",
            f"episodes={cfg.eval_episodes}", f"num_envs={cfg.eval_envs}", f"train_dir={policy_dir}", "render=true",
            f"outputs={out}", "sweep_name=eval"]),
        ("report", [
            py, "-m", "prism_rl.eval.report", str(out / "eval"), "--runs", str(policy_dir),
            "--bootstrap", str(cfg.bootstrap)]),
    ]


def run_quickstart(cfg: QuickstartConfig, *, stream=sys.stdout) -> dict[str, Path]:
    """Run the stages (stopping at the first failure with its command and log) and return where the
    artefacts are."""
    out = Path(cfg.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    logs = out / "logs"
    logs.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    for k, (name, argv) in enumerate(stage_commands(cfg)):
        log = logs / f"{k + 1}_{name.split(' ')[0]}.log"
        t = time.perf_counter()
        print(f"[quickstart] {k + 1}/4 {name} ... (log: {log})", file=stream, flush=True)
        with open(log, "w") as f:
            f.write(" ".join(argv) + "\n\n")
            f.flush()
            res = subprocess.run(argv, stdout=f, stderr=subprocess.STDOUT, cwd=Path(__file__).resolve().parents[2])
        if res.returncode != 0:
            tail = "".join(log.read_text().splitlines(keepends=True)[-30:])
            raise RuntimeError(f"quickstart stage '{name}' failed (exit {res.returncode}); command and log: {log}\n{tail}")
        print(f"[quickstart]     done in {time.perf_counter() - t:.0f} s", file=stream, flush=True)
    where = {
        "table2 (markdown)": out / "eval" / "report" / "table2.md",
        "table2 (csv, latex)": out / "eval" / "report",
        "learning curves": out / "eval" / "report" / "learning_curves.png",
        "videos": out / "eval",
        "tensorboard": out,
        "encoder checkpoint": out / "encoder" / "checkpoint_best.pt",
        "policy checkpoints": out / "policy",
    }
    table = where["table2 (markdown)"]
    print(f"\n[quickstart] finished in {time.perf_counter() - t0:.0f} s. SMALL-SCALE DEMONSTRATION: "
          f"{cfg.policy_frames:,} PPO frames per policy (paper: 200,000,000), {cfg.dataset_samples:,} phase-1 "
          f"samples (paper: 100,000), {cfg.eval_episodes} episodes per setting (paper: 500), one seed; "
          "not the paper's numbers.\n", file=stream)
    if table.is_file():
        print(table.read_text(), file=stream)
    where = {name: path for name, path in where.items() if path.exists()}
    for name, path in where.items():
        print(f"  {name:22s} {path}", file=stream)
    print(f"  (videos: {out / 'eval'}/*/videos/*.gif; TensorBoard: tensorboard --logdir {out})", file=stream)
    return where


def main(argv: list[str] | None = None) -> None:
    defaults = QuickstartConfig()
    parser = argparse.ArgumentParser(prog="python -m prism_rl.eval.quickstart", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=defaults.out)
    parser.add_argument("--smoke", action="store_true", help="tiny budgets: check the wiring only")
    for name in ("policy_frames", "dataset_samples", "eval_episodes"):
        parser.add_argument("--" + name.replace("_", "-"), type=int, default=None)
    args = parser.parse_args(argv)
    cfg = replace(defaults, out=args.out, **(SMOKE if args.smoke else {}))
    overrides = {n: getattr(args, n) for n in ("policy_frames", "dataset_samples", "eval_episodes")
                 if getattr(args, n) is not None}
    cfg = replace(cfg, **overrides)
    print("[quickstart] budgets: " + ", ".join(f"{k}={v}" for k, v in asdict(cfg).items()))
    run_quickstart(cfg)


if __name__ == "__main__":
    main()
