"""Publish a Table 2 sweep as a self-contained folder: ``python -m prism_rl.eval.publish``.

::

    python -m prism_rl.eval.publish outputs/eval/table2 --runs outputs/policy_multirun/* \\
        --encoder outputs/encoder/full/<run>/checkpoint_best.pt --out docs/results

writes to ``--out``:

- ``eval/<job>/records.csv`` and ``summary.json``: every evaluation job's episode records, so
  ``prism-report <out>/eval --out <out> --no-curves`` rebuilds the tables without retraining or
  re-evaluating;
- ``table2.{md,csv,tex}``, ``per_seed.csv`` and ``learning_curves.png`` (from the runs' ``metrics.jsonl``) via :func:`prism_rl.eval.report.write_report`;
- ``checkpoints/<run name>.pt``: each run's ``final.pt`` without optimiser, scheduler and RNG state
  (what evaluation needs, a third of the size; :func:`prism_rl.train.checkpoint.load_policy_checkpoint` reads
  it) and ``checkpoints/encoder.pt``, the frozen phase-1 encoder of the ``prism`` runs
  (``prism-eval ... checkpoint=<out>/checkpoints/prism_seed0.pt encoder_checkpoint=<out>/checkpoints/encoder.pt``).
- ``checkpoints/SHA256SUMS``: the sha256 of each file there (``sha256sum -c`` format); every loader
  checks a listed file against it (:func:`prism_rl.train.checkpoint.check_manifest`).
"""

from __future__ import annotations

import argparse
import shutil
from collections.abc import Sequence
from pathlib import Path

__all__ = ["EVAL_KEEP", "publish"]

#: the files of an evaluation job that the report reads
EVAL_KEEP = ("records.csv", "summary.json")


def publish(sweep_dir: str | Path, out_dir: str | Path, runs: Sequence[str | Path] = (),
            encoder: str | Path | None = None) -> dict[str, Path]:
    """Copy the sweep's records, slim checkpoints and the encoder to ``out_dir``; write the report.

    ``runs``: training run directories (each with ``checkpoints/final.pt``, ``config.json`` and
    ``tb/``). Every input is checked (checkpoints loaded) before anything is written. Returns the
    written paths by name.
    """
    from prism_rl.eval.report import record_files, write_report
    from prism_rl.train.checkpoint import (
        load_encoder_checkpoint,
        load_policy_checkpoint,
        save_checkpoint,
        slim_payload,
        write_manifest,
    )

    sweep_dir, out = Path(sweep_dir), Path(out_dir)
    if not sweep_dir.is_dir():
        raise FileNotFoundError(f"publish: sweep_dir {sweep_dir} is not a directory")
    jobs = [p.parent for p in record_files(sweep_dir)]
    if not jobs:
        raise FileNotFoundError(f"publish: no records.csv under {sweep_dir} (run prism-eval first)")
    run_dirs = [Path(r) for r in runs]
    payloads = {}
    for run in run_dirs:
        final = run / "checkpoints" / "final.pt"
        if not final.is_file():
            raise FileNotFoundError(f"publish: {run} has no checkpoints/final.pt (unfinished run?)")
        payloads[run.name] = slim_payload(load_policy_checkpoint(final))
    if encoder is not None:
        if not Path(encoder).is_file():
            raise FileNotFoundError(f"publish: encoder checkpoint {encoder} not found")
        load_encoder_checkpoint(encoder)  # refuse anything that is not a phase-1 checkpoint

    written: dict[str, Path] = {}
    for job in jobs:
        dest = out / "eval" / job.relative_to(sweep_dir)
        dest.mkdir(parents=True, exist_ok=True)
        for name in EVAL_KEEP:
            if (job / name).is_file():
                shutil.copy2(job / name, dest / name)
    written["eval"] = out / "eval"
    for name, payload in payloads.items():
        written[f"checkpoint:{name}"] = save_checkpoint(out / "checkpoints" / f"{name}.pt", payload)
    if encoder is not None:
        (out / "checkpoints").mkdir(parents=True, exist_ok=True)
        shutil.copy2(encoder, out / "checkpoints" / "encoder.pt")
        written["encoder"] = out / "checkpoints" / "encoder.pt"
    if (out / "checkpoints").is_dir():  # the sha256 of each published file, checked by every loader
        written["manifest"] = write_manifest(out / "checkpoints")
    written.update(write_report(out / "eval", out, run_dirs=run_dirs, curves=bool(run_dirs)))
    return written


def main(argv: list[str] | None = None) -> None:
    from prism_rl.invocation import invoked_as

    parser = argparse.ArgumentParser(prog=invoked_as("publish", "python -m prism_rl.eval.publish"), description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sweep_dir", help="prism-eval sweep directory (job dirs with records.csv)")
    parser.add_argument("--out", required=True, help="folder to publish to, e.g. docs/results")
    parser.add_argument("--runs", nargs="*", default=[], help="training run directories")
    parser.add_argument("--encoder", default=None, help="phase-1 encoder checkpoint of the prism runs")
    args = parser.parse_args(argv)
    for name, path in publish(args.sweep_dir, args.out, args.runs, args.encoder).items():
        print(f"{name}: {path}")  # the command's output: what it wrote (stdout)


if __name__ == "__main__":  # python -m prism_rl.eval.publish (= prism-rl publish)
    main()
