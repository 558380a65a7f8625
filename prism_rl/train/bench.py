"""Training benchmarks and their outputs: ``python -m prism_rl.bench train`` and ``... learning``.

- :func:`bench_throughput`: end-to-end PPO frames/s (collection + optimisation) on the real env;
- :func:`bench_learning`: learning curves, a final held-out evaluation, ``results.{json,md}`` and
  ``success_curve.png`` (``docs/learning/``).

Benchmarks measure speed and learning; tests never time.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from prism_rl.invocation import bench_prog
from prism_rl.io import read_jsonl
from prism_rl.models.height import VARIANTS as VARIANTS_ALL
from prism_rl.train.config import COLLECTORS, compose_config
from prism_rl.train.ppo import PolicyTrainer, train
from prism_rl.train.rollout import EpisodeWindow, build_env, evaluate_policy

__all__ = ["bench_throughput", "bench_learning", "training_seconds", "final_evaluation"]


def bench_throughput(argv: list[str] | None = None) -> dict[str, Any]:
    """End-to-end training frames/s on the real env: ``python -m prism_rl.bench train [options]``.

    Runs ``--warmup + --updates`` PPO updates per variant with ``conf/train.yaml`` defaults (plus
    ``--set`` overrides) and reports the median over the measured updates of: ``fps`` (collection +
    optimisation, what a training run achieves), ``fps_collect`` (collection alone, or the wait for
    the worker's batch with ``collector=async``).
    """
    import argparse
    import tempfile

    ap = argparse.ArgumentParser(prog=bench_prog("train"), description=bench_throughput.__doc__)
    ap.add_argument("--variants", nargs="+", default=["height", "prism"], choices=list(VARIANTS_ALL))
    ap.add_argument("--collectors", nargs="+", default=["sync", "async"], choices=list(COLLECTORS))
    ap.add_argument("--workers", nargs="+", type=int, default=[1],
                    help="collector_workers for async / multi / ray (sync always runs in-process)")
    ap.add_argument("--updates", type=int, default=5, help="measured updates")
    ap.add_argument("--warmup", type=int, default=1, help="updates discarded first")
    ap.add_argument("--encoder", default=None, help="encoder checkpoint for prism (default: untrained)")
    ap.add_argument("--set", nargs="*", default=[], help="extra Hydra overrides, e.g. ppo.num_envs=64")
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    args = ap.parse_args(argv)
    results = []
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs (figures compare only within one "
          "run on an idle machine)", flush=True)
    runs = [(c, w) for c in args.collectors for w in (args.workers if c != "sync" else [1])]
    for variant in args.variants:
        for collector, workers in runs:
            over = [f"policy={variant}", f"collector={collector}", f"collector_workers={workers}", "logger=none",
                    "progress=false", "eval.every=0", *args.set]
            if variant == "prism":
                over.append(f"encoder.checkpoint={args.encoder}" if args.encoder else "encoder.untrained=true")
            cfg = compose_config(over)
            cfg.total_frames = (args.warmup + args.updates) * cfg.ppo.frames_per_batch
            with tempfile.TemporaryDirectory() as run_dir:
                train(cfg, run_dir)
                rows = read_jsonl(Path(run_dir) / "metrics.jsonl")
            rows = rows[args.warmup:]
            row = {"policy": variant, "collector": collector, "workers": workers, "num_envs": cfg.ppo.num_envs,
                   "frames_per_update": cfg.ppo.frames_per_batch, "epochs": cfg.ppo.epochs,
                   "minibatches": cfg.ppo.minibatches,
                   "fps": float(np.median([r["fps"] for r in rows])),
                   "fps_collect": float(np.median([r["fps_collect"] for r in rows])),
                   "updates": len(rows)}
            results.append(row)
            print(f"policy={variant:7s} collector={collector:5s} workers={workers} frames/s {row['fps']:7.0f} "
                  f"(collection {row['fps_collect']:7.0f})", flush=True)
    for row in results:
        if row["policy"] == "prism":  # the bar: prism >= 90 % of height with the same collector
            ref = [r for r in results if r["policy"] == "height" and r["collector"] == row["collector"]
                   and r["workers"] == row["workers"]]
            if ref:
                row["prism_over_height"] = row["fps"] / ref[0]["fps"]
                print(f"prism / height, collector={row['collector']} workers={row['workers']}: "
                      f"{row['prism_over_height']:6.1%} (bar: >= 90%)")
    out = {"command": "python -m prism_rl.bench train " + " ".join(argv or sys.argv[1:]),
           "torch_threads": torch.get_num_threads(), "load_average": os.getloadavg(), "results": results}
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    return out


def bench_learning(argv: list[str] | None = None) -> dict[str, Any]:
    """Learning curves: ``python -m prism_rl.bench learning [options]``.

    Trains each ``--variants`` policy for ``--frames`` frames in the ``train`` setting (``conf/train.yaml``
    defaults plus ``--set`` overrides), evaluating every ``--eval-every`` updates on held-out seeds, then
    evaluates the final policy on ``--final-episodes`` held-out episodes. Writes to ``--out``:
    ``success_curve.png`` (training-window and evaluation success rate against frames),
    ``results.json`` and ``results.md`` (final numbers and the exact command); run directories under
    ``--runs``.
    """
    import argparse

    ap = argparse.ArgumentParser(prog=bench_prog("learning"), description=bench_learning.__doc__)
    ap.add_argument("--variants", nargs="+", default=["height", "prism"], choices=list(VARIANTS_ALL))
    ap.add_argument("--frames", type=float, default=5e6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--encoder", default=None, help="phase-1 encoder checkpoint (required for prism)")
    ap.add_argument("--eval-every", type=int, default=25, help="updates between evaluations")
    ap.add_argument("--eval-episodes", type=int, default=32)
    ap.add_argument("--final-episodes", type=int, default=200)
    ap.add_argument("--collector", default="async", choices=list(COLLECTORS))
    ap.add_argument("--set", nargs="*", default=[], help="extra Hydra overrides")
    ap.add_argument("--runs", default="outputs/policy/bench_learning")
    ap.add_argument("--out", default="docs/learning")
    ap.add_argument("--resume", action="store_true", help="continue killed runs")
    args = ap.parse_args(argv)
    if "prism" in args.variants and args.encoder is None:
        raise SystemExit("bench learning: policy=prism needs --encoder PATH (a phase-1 encoder checkpoint)")
    out_dir, runs_dir = Path(args.out), Path(args.runs)
    out_dir.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {}
    curves: dict[str, tuple[list, list, list, list]] = {}
    for variant in args.variants:
        over = [f"policy={variant}", f"seed={args.seed}", f"collector={args.collector}", "progress=true",
                f"eval.every={args.eval_every}", f"eval.episodes={args.eval_episodes}",
                f"run_name={variant}_seed{args.seed}", f"resume={'auto' if args.resume else 'false'}", *args.set]
        if variant == "prism":
            over.append(f"encoder.checkpoint={args.encoder}")
        cfg = compose_config(over)
        cfg.total_frames = int(args.frames)
        run_dir = runs_dir / cfg.run_name
        with PolicyTrainer(cfg, run_dir) as trainer:
            trainer.train()
            final = final_evaluation(trainer, args.final_episodes)
        rows = read_jsonl(run_dir / "metrics.jsonl")
        evals = read_jsonl(run_dir / "eval.jsonl")
        curves[variant] = ([r["frames"] for r in rows], [r.get("episode/success_rate", float("nan")) for r in rows],
                           [e["frames"] for e in evals], [e["success_rate"] for e in evals])
        results[variant] = {"frames": rows[-1]["frames"], "train_seconds": training_seconds(rows), "final_eval": final,
                            "run_dir": str(run_dir)}
        print(f"{variant}: final success {final['success_rate']:.3f} over {final['episodes']:.0f} episodes",
              flush=True)
    command = "python -m prism_rl.bench learning " + " ".join(argv if argv is not None else sys.argv[1:])
    payload = {"command": command, "results": results}
    (out_dir / "results.json").write_text(json.dumps(payload, indent=2) + "\n")
    _write_learning_markdown(out_dir / "results.md", payload)
    _plot_curves(out_dir / "success_curve.png", curves)
    return payload


def training_seconds(rows: Sequence[Mapping[str, Any]]) -> float:
    """Seconds of collection + optimisation in a run, from its ``metrics.jsonl`` rows (each row's
    ``fps`` is that update's frames over its collect + optimise time), so resumed runs add up."""
    total, previous = 0.0, 0
    for row in rows:
        frames = row["frames"] - previous
        previous = row["frames"]
        if row.get("fps"):
            total += frames / row["fps"]
    return total


def final_evaluation(trainer: PolicyTrainer, episodes: int, chunk: int = 50) -> dict[str, float]:
    """``episodes`` held-out episodes (scenario seeds ``eval.seed + 1 + i``, ``chunk`` envs at a time)."""
    cfg = trainer.cfg
    window = EpisodeWindow(episodes)
    for i in range(math.ceil(episodes / chunk)):
        n = min(chunk, episodes - i * chunk)
        seed = cfg.eval.seed + 1 + i
        env = build_env(cfg, n, seed, trainer.net, trainer.encoder, trainer.env_factory)
        trainer.net.eval()
        evaluate_policy(env, trainer.net.actor, n, cfg.eval.max_steps, seed=seed, window=window)
        env.close()
    out = window.summary()  # an episode still running after eval.max_steps is not counted
    out["episodes"] = float(window.total)
    return out


def _write_learning_markdown(path: Path, payload: Mapping[str, Any]) -> None:
    lines = ["# Learning benchmark", "", "```", payload["command"], "```", "",
             "| policy | frames | training time (h) | success | collision (human) | collision (obstacle) | timeout |"
             " nav time (s) | path length (m) |", "|---|---|---|---|---|---|---|---|---|"]
    for variant, r in payload["results"].items():
        f = r["final_eval"]
        lines.append(
            f"| {variant} | {r['frames']:.3g} | {r['train_seconds'] / 3600:.2f} | {f['success_rate']:.3f} | "
            f"{f['collision_human_rate']:.3f} | {f['collision_obstacle_rate']:.3f} | {f['timeout_rate']:.3f} | "
            f"{f.get('nav_time', float('nan')):.2f} | {f.get('path_length', float('nan')):.2f} |")
    lines += ["", f"Final evaluation: {int(next(iter(payload['results'].values()))['final_eval']['episodes'])} "
              "held-out episodes per policy, deterministic actions. Training time: collection and "
              "optimisation summed over the run's updates (resumed sessions included; periodic "
              "evaluations excluded).", ""]
    path.write_text("\n".join(lines))


def _plot_curves(path: Path, curves: Mapping[str, tuple[list, list, list, list]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for i, (variant, (f, s, ef, es)) in enumerate(curves.items()):
        color = f"C{i}"
        ax.plot(np.asarray(f) / 1e6, s, color=color, alpha=0.5, label=f"{variant} (training episodes)")
        ax.plot(np.asarray(ef) / 1e6, es, "o-", color=color, label=f"{variant} (held-out eval)")
    ax.axhline(0.5, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("frames (millions)")
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
