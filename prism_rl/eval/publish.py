"""Publish a Table 2 sweep as a self-contained folder: ``python -m prism_rl.eval.publish``.

::

    python -m prism_rl.eval.publish outputs/eval/table2 --runs outputs/policy_multirun/* \\
        --encoder outputs/encoder/full/<run>/checkpoint_best.pt --out docs/results

writes to ``--out``:

- ``eval/<job>/records.csv`` and ``summary.json``: every evaluation job's episode records, so
  ``prism-report <out>/eval --out <out> --no-curves`` rebuilds the tables without retraining or
  re-evaluating;
- ``table2.{md,csv,tex}``, ``per_seed.csv`` and ``learning_curves.png`` (from the runs' TensorBoard
  logs) via :func:`prism_rl.eval.report.write_report`;
- ``checkpoints/<run name>.pt``: each run's ``final.pt`` without optimiser, scheduler and RNG state
  (what evaluation needs, a third of the size; :func:`prism_rl.train.policy.load_checkpoint` reads
  it) and ``checkpoints/encoder.pt``, the frozen phase-1 encoder of the ``prism`` runs
  (``prism-eval ... checkpoint=<out>/checkpoints/prism_seed0.pt encoder_checkpoint=<out>/checkpoints/encoder.pt``).
"""

from __future__ import annotations

import argparse
import shutil
from collections.abc import Sequence
from pathlib import Path

from prism_rl.io import atomic_torch_save

__all__ = ["EVAL_KEEP", "publish", "slim_checkpoint"]

#: the files of an evaluation job that the report reads
EVAL_KEEP = ("records.csv", "summary.json")
#: the checkpoint entries evaluation reads (the rest resumes training)
_POLICY_ENTRIES = ("format", "version", "signature", "model", "config", "counters")


def slim_checkpoint(src: str | Path, dst: str | Path) -> Path:
    """Copy a policy checkpoint without its training-only state (optimiser, scheduler, RNGs)."""
    from prism_rl.train.policy import load_checkpoint

    payload = load_checkpoint(src)  # validates (weights_only=True, format, version, entries)
    atomic_torch_save(dst, {k: payload[k] for k in _POLICY_ENTRIES if k in payload})
    return Path(dst)


def publish(sweep_dir: str | Path, out_dir: str | Path, runs: Sequence[str | Path] = (),
            encoder: str | Path | None = None) -> dict[str, Path]:
    """Copy the sweep's records, slim checkpoints and the encoder to ``out_dir``; write the report.

    ``runs``: training run directories (each with ``checkpoints/final.pt``, ``config.json`` and
    ``tb/``). Returns the written paths by name.
    """
    from prism_rl.eval.report import write_report

    sweep_dir, out = Path(sweep_dir), Path(out_dir)
    if not sweep_dir.is_dir():
        raise FileNotFoundError(f"publish: sweep_dir {sweep_dir} is not a directory")
    jobs = sorted(p.parent for p in sweep_dir.rglob("records.csv") if "report" not in p.parts)
    if not jobs:
        raise FileNotFoundError(f"publish: no records.csv under {sweep_dir} (run prism-eval first)")
    run_dirs = [Path(r) for r in runs]
    for run in run_dirs:
        if not (run / "checkpoints" / "final.pt").is_file():
            raise FileNotFoundError(f"publish: {run} has no checkpoints/final.pt (unfinished run?)")
    if encoder is not None and not Path(encoder).is_file():
        raise FileNotFoundError(f"publish: encoder checkpoint {encoder} not found")
    written: dict[str, Path] = {}
    for job in jobs:
        dest = out / "eval" / job.relative_to(sweep_dir)
        dest.mkdir(parents=True, exist_ok=True)
        for name in EVAL_KEEP:
            if (job / name).is_file():
                shutil.copy2(job / name, dest / name)
    written["eval"] = out / "eval"
    for run in run_dirs:
        written[f"checkpoint:{run.name}"] = slim_checkpoint(run / "checkpoints" / "final.pt",
                                                            out / "checkpoints" / f"{run.name}.pt")
    if encoder is not None:
        from prism_rl.train.encoder import load_checkpoint as load_encoder_checkpoint

        load_encoder_checkpoint(encoder)  # refuse anything that is not a phase-1 checkpoint
        (out / "checkpoints").mkdir(parents=True, exist_ok=True)
        shutil.copy2(encoder, out / "checkpoints" / "encoder.pt")
        written["encoder"] = out / "checkpoints" / "encoder.pt"
    written.update(write_report(out / "eval", out, run_dirs=run_dirs, curves=bool(run_dirs)))
    return written


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m prism_rl.eval.publish", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sweep_dir", help="prism-eval sweep directory (job dirs with records.csv)")
    parser.add_argument("--out", required=True, help="folder to publish to, e.g. docs/results")
    parser.add_argument("--runs", nargs="*", default=[], help="training run directories")
    parser.add_argument("--encoder", default=None, help="phase-1 encoder checkpoint of the prism runs")
    args = parser.parse_args(argv)
    for name, path in publish(args.sweep_dir, args.out, args.runs, args.encoder).items():
        print(f"{name}: {path}")


if __name__ == "__main__":
    main()
