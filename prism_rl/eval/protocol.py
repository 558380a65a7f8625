"""The learner protocol: ``python -m prism_rl.bench robustness``, a measure of a learner, not of a seed.

A PPO learner whose runs land in a fast or a slow ("stalled") mode by the seed cannot compare inputs:
two seeds per arm say more about the modes than about the arms. The protocol trains every
``(config, arm, seed)`` of ``conf/bench/robustness.yaml`` for one short budget (with the LR schedule
of that budget) and reads each run the same way:

- **held-out success**: ``final_episodes`` deterministic episodes of the fixed evaluation list
  (scenario seeds ``eval.seed + 1 + i``, :func:`prism_rl.train.bench.final_evaluation`), with the
  human-collision, obstacle-collision and timeout rates;
- **training-window success**: the mean over the updates whose frames lie in ``window`` of the
  success rate of the last ``episode_window`` training episodes (``metrics.jsonl``), with the
  window's timeout and human-collision rates;
- **slow**: a seed whose training-window success is ``<= slow_threshold``;
- **take-off**: the first frame at which that training success reaches ``takeoff_success`` (None: not
  within the budget), which says when a run starts to reach goals, where "slow" says only whether it
  had by the window.

Per ``(config, arm)`` the report gives the number of seeds and of slow seeds, the mean held-out success
with a Student-t interval across seeds, and each arm's difference from ``height`` (Welch's t interval
across seeds; seeds of two arms are not paired). Run directories: ``<runs>/<config>/<arm>_seed<k>``
(``resume=auto``: a killed run continues, a finished one is only read). Outputs in ``--out``:
``results.json`` (every run and every aggregate), ``results.md`` (the table), ``curves.png`` and
``curves.csv`` (every run's training-window rates per update, and its held-out evaluations).

The report is cumulative: it holds the runs of the ``results.json`` and ``curves.csv`` already in
``--out`` (:func:`read_report`: the published record of runs whose directories are gone) and every
finished run directory (which replaces the record of the same run). Two processes may share the machine
when their ``--seeds`` or ``--configs`` are disjoint (each run directory has one writer);
``--report-only`` then reads everything that exists.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from prism_rl.io import atomic_write_text, read_jsonl

__all__ = ["ProtocolConfig", "load_protocol", "run_overrides", "window_rates", "takeoff_frame", "run_figures", "read_run",
           "read_report", "summarise", "same_seed_pairs", "main"]

log = logging.getLogger(__name__)

#: the final evaluation's rates kept per run
FINAL_RATES = ("success_rate", "collision_human_rate", "collision_obstacle_rate", "timeout_rate")
#: the training-window rates kept per run (``metrics.jsonl`` columns without the ``episode/`` prefix)
WINDOW_RATES = ("success_rate", "timeout_rate", "collision_human_rate")


class ProtocolConfig:
    """``conf/bench/robustness.yaml``, checked: every problem names the field and what is allowed."""

    FIELDS = ("frames", "window", "slow_threshold", "takeoff_success", "final_episodes", "regime", "seeds", "arms",
              "common", "configs", "controls")
    #: fields a protocol file may leave out, with their default
    OPTIONAL = {"controls": {}}

    def __init__(self, values: Mapping[str, Any]):
        from prism_rl.models.height import VARIANTS

        values = {**self.OPTIONAL, **values}
        unknown = sorted(set(values) - set(self.FIELDS))
        missing = sorted(set(self.FIELDS) - set(values))
        problems = [f"unknown field(s) {unknown}; known: {', '.join(self.FIELDS)}"] if unknown else []
        problems += [f"missing field(s) {missing}"] if missing else []
        if problems:
            raise ValueError("robustness protocol: " + "; ".join(problems))
        self.frames = values["frames"]
        self.window = list(values["window"])
        self.slow_threshold = values["slow_threshold"]
        self.takeoff_success = values["takeoff_success"]
        self.final_episodes = values["final_episodes"]
        self.regime = values["regime"]
        self.seeds = list(values["seeds"])
        self.arms = list(values["arms"])
        self.common = [str(o) for o in values["common"]]
        self.configs = {str(k): [str(o) for o in v] for k, v in dict(values["configs"]).items()}
        self.controls = {str(k): str(v) for k, v in dict(values["controls"] or {}).items()}

        def need(ok: bool, field: str, what: str) -> None:
            if not ok:
                problems.append(f"{field}={values[field]!r} {what}")

        integer = (int, np.integer)
        need(isinstance(self.frames, integer) and self.frames >= 1, "frames", "must be an integer >= 1")
        need(len(self.window) == 2 and all(isinstance(w, (int, float)) for w in self.window)
             and 0 <= self.window[0] <= self.window[1], "window", "must be [first frame, last frame], first <= last")
        need(isinstance(self.slow_threshold, (int, float)) and 0 <= self.slow_threshold <= 1, "slow_threshold",
             "must lie in [0, 1]")
        need(isinstance(self.takeoff_success, (int, float)) and 0 < self.takeoff_success <= 1, "takeoff_success",
             "must lie in (0, 1]")
        need(isinstance(self.final_episodes, integer) and self.final_episodes >= 1, "final_episodes",
             "must be an integer >= 1")
        need(all(isinstance(s, integer) and s >= 0 for s in self.seeds) and len(set(self.seeds)) == len(self.seeds),
             "seeds", "must be distinct integers >= 0")
        need(all(a in VARIANTS for a in self.arms), "arms", f"must be policy variants of {', '.join(VARIANTS)}")
        need(bool(self.configs), "configs", "must name at least one config")
        need(all(c in self.configs and r in self.configs and c != r and r not in self.controls
                 for c, r in self.controls.items()), "controls",
             f"must map a control config to another, non-control config (configs: {', '.join(self.configs)})")
        if problems:
            raise ValueError("robustness protocol: " + "; ".join(problems))

    def select(self, configs: Sequence[str] | None = None, arms: Sequence[str] | None = None,
               seeds: Sequence[int] | None = None) -> tuple[list[str], list[str], list[int]]:
        """The chosen subsets (None: all); an unknown name is a ``ValueError`` listing the known ones."""
        from prism_rl.models.height import VARIANTS

        configs = list(self.configs) if configs is None else list(configs)
        bad = [c for c in configs if c not in self.configs]
        if bad:
            raise ValueError(f"--configs {bad} unknown; known: {', '.join(self.configs)}")
        arms = self.arms if arms is None else list(arms)
        bad = [a for a in arms if a not in VARIANTS]
        if bad:
            raise ValueError(f"--arms {bad} unknown; allowed: {', '.join(VARIANTS)}")
        seeds = self.seeds if seeds is None else list(seeds)
        if any(s < 0 for s in seeds):
            raise ValueError(f"--seeds {seeds} must be integers >= 0")
        return configs, arms, seeds


def load_protocol(path: str | Path | None = None) -> ProtocolConfig:
    """The protocol of ``path`` (default: the packaged ``conf/bench/robustness.yaml``)."""
    from omegaconf import OmegaConf

    if path is None:
        from prism_rl import CONF_DIR

        path = Path(CONF_DIR) / "bench" / "robustness.yaml"
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"robustness protocol {path}: no such file")
    return ProtocolConfig(OmegaConf.to_container(OmegaConf.load(path), resolve=True))


def run_overrides(protocol: ProtocolConfig, config: str, arm: str, seed: int, extra: Sequence[str] = ()) -> list[str]:
    """The ``prism-train`` overrides of one run (what ``prism-train`` itself would be given)."""
    return [f"regime={protocol.regime}", f"policy={arm}", f"seed={seed}", f"total_frames={protocol.frames}",
            f"run_name={arm}_seed{seed}", "resume=auto", *protocol.common, *protocol.configs[config], *extra]


def window_rates(rows: Sequence[Mapping[str, Any]], window: Sequence[float]) -> dict[str, float] | None:
    """Mean training-window rates over the ``metrics.jsonl`` rows with ``window[0] <= frames <= window[1]``
    (None when no row lies there: the run has not got that far)."""
    inside = [r for r in rows if window[0] <= r["frames"] <= window[1] and "episode/success_rate" in r]
    if not inside:
        return None
    return {name: float(np.mean([r[f"episode/{name}"] for r in inside])) for name in WINDOW_RATES}


def takeoff_frame(rows: Sequence[Mapping[str, Any]], success: float) -> int | None:
    """The first ``frames`` of the ``metrics.jsonl`` rows whose training success rate is ``>= success``
    (None when no row reaches it)."""
    return next((int(r["frames"]) for r in rows if r.get("episode/success_rate", -1.0) >= success), None)


def run_figures(frames: int, rows: Sequence[Mapping[str, Any]], ev: Mapping[str, Any],
                protocol: ProtocolConfig) -> dict[str, Any]:
    """The protocol figures of a run trained for ``frames``, from its ``metrics.jsonl`` rows and its final
    evaluation ``ev`` (``episodes`` and the :data:`FINAL_RATES`)."""
    window = window_rates(rows, protocol.window)
    out = {"frames": int(frames), "final_episodes": int(ev["episodes"]),
           **{f"final_{k}": ev[k] for k in FINAL_RATES},
           **{f"window_{k}": (window or {}).get(k, float("nan")) for k in WINDOW_RATES}}
    out["slow"] = bool(window is not None and window["success_rate"] <= protocol.slow_threshold)
    out["takeoff_frames"] = takeoff_frame(rows, protocol.takeoff_success)
    out["curve"] = [[r["frames"], *(r[f"episode/{k}"] for k in WINDOW_RATES)] for r in rows
                    if all(f"episode/{k}" in r for k in WINDOW_RATES)]
    return out


def read_run(run_dir: Path, protocol: ProtocolConfig) -> dict[str, Any] | None:
    """One run's protocol figures (None while it has not reached ``frames`` or has no final evaluation)."""
    metrics = run_dir / "metrics.jsonl"
    final = run_dir / "final_eval.json"
    if not metrics.is_file() or not final.is_file():
        return None
    rows = read_jsonl(metrics)  # a torn last line (a run killed mid-append) is dropped with a warning
    ev = json.loads(final.read_text())
    if not rows or rows[-1]["frames"] < protocol.frames or ev["frames"] != rows[-1]["frames"]:
        return None
    out = run_figures(rows[-1]["frames"], rows, ev, protocol)
    evals = run_dir / "eval.jsonl"
    if evals.is_file():
        out["eval_curve"] = [[e["frames"], e["success_rate"]] for e in read_jsonl(evals)]
    return out


#: the protocol fields that decide what a run trains and how it is evaluated: an earlier report's run counts
#: as this protocol's only when these agree (window, thresholds and take-off are recomputed from its curve)
TRAINING_FIELDS = ("frames", "final_episodes", "regime", "common")


def read_report(out_dir: Path, protocol: ProtocolConfig) -> dict[str, dict[str, dict[int, dict[str, Any]]]]:
    """The runs of an earlier report in ``out_dir`` (its ``results.json`` and ``curves.csv``), as
    :func:`read_run` gives them: the published record of runs whose directories are gone. A run is kept
    when the earlier report trained it as ``protocol`` would (the :data:`TRAINING_FIELDS` and the config's
    overrides agree; a run that does not is dropped with a warning naming the field); its window rates,
    slow flag and take-off are recomputed from its curve with ``protocol``'s window and thresholds."""
    results, curves = out_dir / "results.json", out_dir / "curves.csv"
    if not results.is_file():
        return {}
    if not curves.is_file():
        log.warning("[robustness] %s has no %s beside it: its runs are not read", results, curves.name)
        return {}
    payload = json.loads(results.read_text())
    stored = payload.get("protocol", {})
    differs = [f for f in TRAINING_FIELDS if stored.get(f) != getattr(protocol, f)]
    if differs:
        log.warning("[robustness] %s was made with another %s: its runs are not read", results, ", ".join(differs))
        return {}
    window: dict[tuple[str, str, int], list] = {}
    evals: dict[tuple[str, str, int], list] = {}
    with curves.open(newline="") as fh:
        for row in csv.DictReader(fh):
            key = (row["config"], row["arm"], int(row["seed"]))
            if row["source"] == "eval":
                evals.setdefault(key, []).append([int(row["frames"]), float(row["success_rate"])])
            else:
                window.setdefault(key, []).append(
                    {"frames": int(row["frames"]), **{f"episode/{k}": float(row[k]) for k in WINDOW_RATES}})
    runs: dict[str, dict[str, dict[int, dict[str, Any]]]] = {}
    for config, arms in payload.get("runs", {}).items():
        if stored.get("configs", {}).get(config) != protocol.configs.get(config):
            log.warning("[robustness] %s: config %r has other overrides now: its runs are not read", results, config)
            continue
        for arm, seeds in arms.items():
            for seed, r in seeds.items():
                ev = {"episodes": r["final_episodes"], **{k: r[f"final_{k}"] for k in FINAL_RATES}}
                out = run_figures(r["frames"], window.get((config, arm, int(seed)), []), ev, protocol)
                if (config, arm, int(seed)) in evals:
                    out["eval_curve"] = evals[(config, arm, int(seed))]
                runs.setdefault(config, {}).setdefault(arm, {})[int(seed)] = out
    return runs


def _mean_ci(values: Sequence[float], episodes: int | None = None) -> dict[str, Any]:
    """Mean of per-seed rates with a logit-scale Student-t interval across seeds (inside [0, 1],
    :func:`prism_rl.eval.stats.rate_t_interval`; ``episodes``: per seed, when known)."""
    from prism_rl.eval.stats import rate_t_interval

    v = [x for x in values if math.isfinite(x)]
    if not v:
        return {"mean": float("nan"), "low": float("nan"), "high": float("nan"), "n": 0}
    lo, hi = rate_t_interval(v, episodes=episodes) if len(v) >= 2 else (float("nan"), float("nan"))
    return {"mean": float(np.mean(v)), "low": lo, "high": hi, "n": len(v)}


def _welch(a: Sequence[float], b: Sequence[float]) -> dict[str, Any]:
    """Mean of ``a`` minus mean of ``b`` with Welch's 95 % t interval (NaN bounds with < 2 seeds a side)."""
    from scipy.stats import ttest_ind

    diff = float(np.mean(a) - np.mean(b)) if len(a) and len(b) else float("nan")
    if len(a) < 2 or len(b) < 2 or (np.std(a) == 0 and np.std(b) == 0):
        return {"diff": diff, "low": float("nan"), "high": float("nan")}
    ci = ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    return {"diff": diff, "low": float(ci.low), "high": float(ci.high)}


def _height_of(runs: Mapping[str, Mapping[str, Any]], config: str, controls: Mapping[str, str]):
    """The ``height`` runs a config's arms are compared with: its own, else its reference config's
    (``controls``), else None."""
    for c in (config, controls.get(config)):
        if c in runs and "height" in runs[c]:
            return runs[c]["height"]
    return None


def summarise(runs: Mapping[str, Mapping[str, Mapping[int, Mapping[str, Any]]]],
              controls: Mapping[str, str] | None = None) -> dict[str, dict[str, Any]]:
    """``runs[config][arm][seed]`` (:func:`read_run` figures) -> per config and arm: seeds, slow seeds,
    held-out and training-window figures (mean and logit-scale Student-t interval across seeds), and ``vs_height``
    (Welch's interval of the held-out success difference from ``height`` of the same config, or of the
    reference config of a control config without its own). ``controls``: control config -> reference
    config; a control's arm also gets ``vs_reference`` (Welch, against the same arm of the reference)."""
    controls = controls or {}
    out: dict[str, dict[str, Any]] = {}
    for config, arms in runs.items():
        out[config] = {}
        for arm, seeds in arms.items():
            rows = [seeds[s] for s in sorted(seeds)]
            entry = {"seeds": sorted(seeds), "slow_seeds": [s for s in sorted(seeds) if seeds[s]["slow"]],
                     "takeoff_frames": [seeds[s].get("takeoff_frames") for s in sorted(seeds)]}
            for name in [f"final_{k}" for k in FINAL_RATES] + [f"window_{k}" for k in WINDOW_RATES]:
                n = {int(r["final_episodes"]) for r in rows if r.get("final_episodes")}
                episodes = n.pop() if name.startswith("final_") and len(n) == 1 else None
                entry[name] = _mean_ci([r[name] for r in rows], episodes)
            out[config][arm] = entry
        height = _height_of(runs, config, controls)
        reference = runs.get(controls.get(config), {})
        for arm, seeds in arms.items():
            success = [seeds[s]["final_success_rate"] for s in sorted(seeds)]
            if height is not None and arm != "height":
                out[config][arm]["vs_height"] = _welch(
                    success, [height[s]["final_success_rate"] for s in sorted(height)])
            if arm in reference:
                out[config][arm]["vs_reference"] = _welch(
                    success, [reference[arm][s]["final_success_rate"] for s in sorted(reference[arm])])
    return out


def same_seed_pairs(runs: Mapping[str, Mapping[str, Mapping[int, Mapping[str, Any]]]],
                    controls: Mapping[str, str] | None = None) -> dict[str, dict[str, Any]]:
    """Per arm other than ``height``: every (config, seed) that both it and ``height`` ran, pooled over the
    configs, with the held-out success difference arm - height of each pair, how many are below zero, the
    mean difference with its 95 % Student-t interval and the two-sided sign test's p (ties left out).
    The two runs of a pair share the seed, not the initial weights (the networks differ in width).
    A control config (``controls``: control -> reference config) is not pooled: its arm has its own row,
    ``"<arm> (<control>)"``, against the ``height`` of its reference when it has none of its own."""
    from scipy.stats import binomtest

    from prism_rl.eval.stats import t_interval

    controls = controls or {}
    groups: dict[tuple[bool, str], list] = {}  # (a control?, row label): pooled arms first
    for config, arms in runs.items():
        height = _height_of(runs, config, controls)
        if height is None:
            continue
        for arm, seeds in arms.items():
            if arm == "height":
                continue
            key = (config in controls, f"{arm} ({config})" if config in controls else arm)
            groups.setdefault(key, []).extend(
                [config, seed, float(seeds[seed]["final_success_rate"] - height[seed]["final_success_rate"])]
                for seed in sorted(seeds) if seed in height)
    out: dict[str, dict[str, Any]] = {}
    for (_, key), pairs in sorted(groups.items()):
        if not pairs:
            continue
        d = np.array([p[2] for p in pairs])
        lower, higher = int((d < 0).sum()), int((d > 0).sum())
        entry = {"pairs": pairs, "n": len(pairs), "lower": lower, "higher": higher, "mean_diff": float(d.mean()),
                 "low": float("nan"), "high": float("nan"), "sign_p": float("nan")}
        if len(d) >= 2 and d.std() > 0:
            entry["low"], entry["high"] = t_interval(d)
        if lower + higher:
            entry["sign_p"] = float(binomtest(lower, lower + higher, 0.5).pvalue)
        out[key] = entry
    return out


def _fmt(ci: Mapping[str, Any]) -> str:
    if not math.isfinite(ci["mean"]):
        return "-"
    if not math.isfinite(ci["low"]):
        return f"{ci['mean']:.3f}"
    return f"{ci['mean']:.3f} [{ci['low']:.3f}, {ci['high']:.3f}]"


def _takeoffs(frames: Sequence[int | None]) -> str:
    """Per-seed take-off frames in millions, ``never`` where a seed did not take off."""
    return ", ".join("never" if f is None else f"{f / 1e6:.2f}" for f in frames)


def _diff(d: Mapping[str, Any] | None) -> str:
    if d is None:
        return "-"
    return f"{d['diff']:+.3f}" + (f" [{d['low']:+.3f}, {d['high']:+.3f}]" if math.isfinite(d["low"]) else "")


def markdown(summary: Mapping[str, Mapping[str, Any]], protocol: ProtocolConfig, command: str,
             pairs: Mapping[str, Mapping[str, Any]] | None = None) -> str:
    """The protocol table: one row per config and arm; the controls against their reference configs;
    then the same-seed pairs (:func:`same_seed_pairs`)."""
    lo, hi = (f"{w / 1e6:g}e6" for w in protocol.window)
    lines = [
        "| config | arm | seeds | slow seeds | take-off (1e6 frames) | held-out success | vs height | human coll. | "
        f"timeouts | window success ({lo}-{hi}) | window timeouts | window human coll. |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for config, arms in summary.items():
        for arm, e in arms.items():
            lines.append(
                f"| {config} | {arm} | {len(e['seeds'])} ({', '.join(map(str, e['seeds']))}) | "
                f"{len(e['slow_seeds'])}{' (' + ', '.join(map(str, e['slow_seeds'])) + ')' if e['slow_seeds'] else ''} | "
                f"{_takeoffs(e.get('takeoff_frames', []))} | {_fmt(e['final_success_rate'])} | {_diff(e.get('vs_height'))} | {_fmt(e['final_collision_human_rate'])} | "
                f"{_fmt(e['final_timeout_rate'])} | {_fmt(e['window_success_rate'])} | "
                f"{_fmt(e['window_timeout_rate'])} | {_fmt(e['window_collision_human_rate'])} |")
    lines += ["", f"{protocol.frames:,} frames per run (`{protocol.regime}` regime); held-out: "
              f"{protocol.final_episodes} episodes of the fixed evaluation list, deterministic actions; "
              f"window: mean over the updates between {lo} and {hi} frames of the success rate of the last "
              f"training episodes; slow: window success <= {protocol.slow_threshold}; take-off: per seed, the first "
              f"frame at which that success reaches {protocol.takeoff_success}. Intervals: Student-t "
              "across seeds on the logit scale (95 %, inside [0, 1]); vs height: Welch's t interval of the difference "
              "across seeds" + (" (a control config without `height` runs is compared with its reference's)"
                                if protocol.controls else "") + ".", ""]
    controls = [(c, arm, e) for c, arms in summary.items() if c in protocol.controls for arm, e in arms.items()]
    if controls:
        lines += ["| control | arm | reference | vs the reference's same arm | vs the reference's height |",
                  "|---|---|---|---|---|"]
        for c, arm, e in controls:
            lines.append(f"| {c} | {arm} | {protocol.controls[c]} | {_diff(e.get('vs_reference'))} | "
                         f"{_diff(e.get('vs_height'))} |")
        lines += ["", "Held-out success, Welch's t interval of the difference across seeds.", ""]
    if pairs:
        lines += ["| arm - height, same seed, every config | pairs | arm lower | mean difference [95 % t] | sign test p |",
                  "|---|---|---|---|---|"]
        for arm, e in pairs.items():
            diff = _diff({"diff": e["mean_diff"], "low": e["low"], "high": e["high"]})
            p = "-" if not math.isfinite(e["sign_p"]) else f"{e['sign_p']:.3f}"
            lines.append(f"| {arm} | {e['n']} | {e['lower']} | {diff} | {p} |")
        lines += ["", "Held-out success of each (config, seed) that the arm and `height` both ran, pooled over the "
                  "configs (different learners); a pair shares the seed, not the initial weights. Sign test: "
                  "two-sided, ties left out.", ""]
    lines += ["```", command, "```", ""]
    return "\n".join(lines)


def plot(runs: Mapping[str, Mapping[str, Mapping[int, Mapping[str, Any]]]], protocol: ProtocolConfig,
         path: Path) -> None:
    """Training-window success against frames: a panel per config, a colour per arm, a line per seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    configs = list(runs)
    cols = min(3, len(configs))
    rows = math.ceil(len(configs) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False, sharey=True)
    arms = sorted({a for c in runs.values() for a in c})
    for ax, config in zip(axes.ravel(), configs):
        for arm, seeds in runs[config].items():
            colour = f"C{arms.index(arm)}"
            curves = [np.asarray(r["curve"], dtype=float).reshape(-1, 1 + len(WINDOW_RATES))
                      for _, r in sorted(seeds.items())]
            for i, curve in enumerate(c for c in curves if len(c)):
                ax.plot(curve[:, 0] / 1e6, curve[:, 1], color=colour, lw=0.9, alpha=0.8, label=arm if i == 0 else None)
        ax.axhline(protocol.slow_threshold, color="grey", lw=0.8, ls="--")
        ax.axvspan(protocol.window[0] / 1e6, protocol.window[1] / 1e6, color="grey", alpha=0.12)
        ax.set_title(config, fontsize=10)
        ax.set_xlabel("frames (millions)")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    for ax in axes.ravel()[len(configs):]:
        ax.axis("off")
    axes[0, 0].set_ylabel("training-window success")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    tmp.replace(path)


def curves_csv(runs: Mapping[str, Mapping[str, Mapping[int, Mapping[str, Any]]]]) -> str:
    """Every run's curves as CSV rows ``config,arm,seed,source,frames,<rates>``: ``source`` is ``window``
    (the training-window rates of each update) or ``eval`` (the periodic held-out success)."""
    lines = ["config,arm,seed,source,frames," + ",".join(WINDOW_RATES)]
    for config, arms in runs.items():
        for arm, seeds in arms.items():
            for seed, r in sorted(seeds.items()):
                lines += [f"{config},{arm},{seed},window,{int(f)}," + ",".join(f"{v:.4f}" for v in rates)
                          for f, *rates in r["curve"]]
                lines += [f"{config},{arm},{seed},eval,{int(f)},{v:.4f},," for f, v in r.get("eval_curve", [])]
    return "\n".join(lines) + "\n"


def train_and_evaluate(protocol: ProtocolConfig, config: str, arm: str, seed: int, run_dir: Path,
                       extra: Sequence[str] = ()) -> None:
    """Train one run to ``protocol.frames`` (continuing a killed one) and write ``final_eval.json``."""
    from prism_rl.train.bench import final_evaluation
    from prism_rl.train.config import compose_config
    from prism_rl.train.ppo import PolicyTrainer

    cfg = compose_config(run_overrides(protocol, config, arm, seed, extra))
    final = run_dir / "final_eval.json"
    if read_run(run_dir, protocol) is not None:  # finished and evaluated: only read
        return
    with PolicyTrainer(cfg, run_dir) as trainer:
        trainer.train()
        ev = final_evaluation(trainer, protocol.final_episodes)
        atomic_write_text(final, json.dumps({"frames": trainer.frames, **ev}, indent=1) + "\n")
    log.info("[robustness] %s %s seed %s: held-out success %.3f (%d episodes)", config, arm, seed,
             ev["success_rate"], protocol.final_episodes)


def collect(protocol: ProtocolConfig, runs_dir: Path, configs, arms, seeds) -> dict:
    runs: dict[str, dict[str, dict[int, dict]]] = {}
    for config in configs:
        for arm in arms:
            for seed in seeds:
                r = read_run(runs_dir / config / f"{arm}_seed{seed}", protocol)
                if r is not None:
                    runs.setdefault(config, {}).setdefault(arm, {})[seed] = r
    return runs


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """``python -m prism_rl.bench robustness [--configs ...] [--arms ...] [--seeds ...] [--report-only]``."""
    from prism_rl.invocation import bench_prog

    prog = bench_prog("robustness")
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--protocol", default=None, help="protocol YAML (default: conf/bench/robustness.yaml)")
    ap.add_argument("--configs", nargs="+", default=None, help="configs of the protocol to run (default: all)")
    ap.add_argument("--arms", nargs="+", default=None, help="policy variants (default: the protocol's arms)")
    ap.add_argument("--seeds", nargs="+", type=int, default=None, help="training seeds (default: the protocol's)")
    ap.add_argument("--set", nargs="*", default=[], help="extra prism-train overrides of every run")
    ap.add_argument("--runs", default="outputs/policy/robustness", help="run directories: <runs>/<config>/<arm>_seed<k>")
    ap.add_argument("--out", default="docs/learning/robustness", help="results.json, results.md, curves.png")
    ap.add_argument("--report-only", action="store_true", help="train nothing: report the finished runs")
    args = ap.parse_args(argv)
    try:
        protocol = load_protocol(args.protocol)
        configs, arms, seeds = protocol.select(args.configs, args.arms, args.seeds)
        if not args.report_only:  # every run's config is checked before the first one trains
            from prism_rl.train.config import compose_config

            for config in configs:
                for arm in arms:
                    compose_config(run_overrides(protocol, config, arm, seeds[0], args.set))
    except (ValueError, FileNotFoundError) as err:
        raise SystemExit(f"{prog}: error: {err}") from None
    runs_dir, out_dir = Path(args.runs), Path(args.out)
    if not args.report_only:
        for seed in seeds:
            for config in configs:
                for arm in arms:
                    train_and_evaluate(protocol, config, arm, seed, runs_dir / config / f"{arm}_seed{seed}", args.set)
    # the report covers every config, arm and seed of the protocol that has finished
    from prism_rl.models.height import VARIANTS

    all_configs, all_arms = list(protocol.configs), list(VARIANTS)
    found_seeds = sorted({int(p.name.rsplit("_seed", 1)[1]) for p in runs_dir.glob("*/*_seed*")
                          if p.name.rsplit("_seed", 1)[1].isdigit()})
    fresh = collect(protocol, runs_dir, all_configs, all_arms, found_seeds)
    merged = read_report(out_dir, protocol)  # runs of the earlier report, then the finished run directories
    for config, arms_ in fresh.items():
        for arm, seeds_ in arms_.items():
            merged.setdefault(config, {}).setdefault(arm, {}).update(seeds_)
    runs = {c: {a: dict(sorted(merged[c][a].items())) for a in all_arms if a in merged[c]}
            for c in all_configs if c in merged}
    command = "python -m prism_rl.bench robustness " + " ".join(sys.argv[1:] if argv is None else argv)
    summary = summarise(runs, protocol.controls)
    pairs = same_seed_pairs(runs, protocol.controls)
    payload = {"command": command, "protocol": {f: getattr(protocol, f) for f in ProtocolConfig.FIELDS},
               "summary": summary, "pairs": pairs,
               "runs": {c: {a: {str(s): {k: v for k, v in r.items() if "curve" not in k} for s, r in seeds_.items()}
                            for a, seeds_ in arms_.items()} for c, arms_ in runs.items()}}
    if runs:
        out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out_dir / "results.json", json.dumps(payload, indent=1) + "\n")
        atomic_write_text(out_dir / "results.md", markdown(summary, protocol, command, pairs))
        plot(runs, protocol, out_dir / "curves.png")
        atomic_write_text(out_dir / "curves.csv", curves_csv(runs))
        print(markdown(summary, protocol, command, pairs))  # the command's output: the table (stdout)
    else:
        log.info("[robustness] no finished run to report yet")
    return payload
