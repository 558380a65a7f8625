"""``prism-rl headroom`` (Hydra, ``conf/headroom.yaml``) and ``prism-rl headroom-report``.

::

    prism-rl headroom crowd_model=nominal env.robot_visible_fraction=0.2
    prism-rl headroom -m crowd_model=true,nominal,constant_velocity,estimated env.goal_distance='[5,6]','[7,9]'
    prism-rl headroom-report outputs/headroom/<sweep> [--out docs/headroom]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from prism_rl import CONF_DIR

__all__ = ["headroom_main", "report_main"]


def _validate(values: dict, job_dir: Path | None):
    """The whole cell config (Hydra's bookkeeping keys dropped); a job directory holding another cell is refused."""
    from prism_rl.headroom.probe import HeadroomConfig, check_cell_dir

    values = {k: v for k, v in values.items() if k not in ("sweep_name", "cell")}
    cfg = HeadroomConfig.from_dict(values)
    if job_dir is not None:
        check_cell_dir(cfg, job_dir)
    return cfg


def headroom_main(argv: list[str] | None = None) -> None:
    """One headroom cell per Hydra job (``-m`` for sweeps); every job's config is checked before Hydra
    writes anything (:func:`prism_rl.launch.hydra_app`); a finished cell is kept on a re-run."""
    from prism_rl.headroom.probe import run_cell
    from prism_rl.invocation import invoked_as
    from prism_rl.launch import hydra_app

    hydra_app(invoked_as("headroom", "prism-rl headroom"), "headroom", _validate,
              lambda cfg, job_dir: run_cell(cfg, job_dir, progress=True), argv)


def report_main(argv: list[str] | None = None) -> None:
    """``prism-rl headroom-report <sweep dir>``: the headroom table (Markdown, CSV) and figure."""
    from prism_rl.headroom.report import write_report

    parser = argparse.ArgumentParser(prog="prism-rl headroom-report", description=report_main.__doc__)
    parser.add_argument("sweep_dirs", nargs="+", help="directories holding headroom cells (summary.json + records.csv)")
    parser.add_argument("--out", default="docs/headroom", help="output directory")
    parser.add_argument("--bootstrap", type=int, default=4000, help="bootstrap replicates of each interval")
    args = parser.parse_args(argv)
    for name, path in write_report(args.sweep_dirs, args.out, n_boot=args.bootstrap).items():
        print(f"{name}: {path}")  # the command's output: what it wrote (stdout)


if __name__ == "__main__":  # pragma: no cover
    headroom_main()
