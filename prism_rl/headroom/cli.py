"""``prism-rl headroom`` (Hydra, ``conf/headroom.yaml``) and ``prism-rl headroom-report``.

::

    prism-rl headroom crowd_model=nominal env.robot_visible_fraction=0.2
    prism-rl headroom -m crowd_model=true,nominal,constant_velocity,estimated env.goal_distance='[5,6]','[7,9]'
    prism-rl headroom-report outputs/headroom/<sweep> [--out docs/headroom]
"""

from __future__ import annotations

import argparse
import sys

from prism_rl import CONF_DIR

__all__ = ["headroom_main", "report_main"]


def headroom_main(argv: list[str] | None = None) -> None:
    """One headroom cell per Hydra job (``-m`` for sweeps); the config is validated before any work."""
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import DictConfig, OmegaConf

    from prism_rl.headroom.probe import HeadroomConfig, run_cell

    if argv is not None:
        sys.argv = [sys.argv[0]] + list(argv)

    @hydra.main(config_path=str(CONF_DIR), config_name="headroom", version_base=None)
    def _main(dcfg: DictConfig) -> None:
        values = OmegaConf.to_container(dcfg, resolve=True)
        for name in ("sweep_name", "cell"):
            values.pop(name, None)
        cfg = HeadroomConfig.from_dict(values)
        run_cell(cfg, HydraConfig.get().runtime.output_dir, progress=True)

    _main()


def report_main(argv: list[str] | None = None) -> None:
    """``prism-rl headroom-report <sweep dir>``: the headroom table (Markdown, CSV) and figure."""
    from prism_rl.headroom.report import write_report

    parser = argparse.ArgumentParser(prog="prism-rl headroom-report", description=report_main.__doc__)
    parser.add_argument("sweep_dirs", nargs="+", help="directories holding headroom cells (summary.json + records.csv)")
    parser.add_argument("--out", default="docs/headroom", help="output directory")
    parser.add_argument("--bootstrap", type=int, default=4000, help="bootstrap replicates of each interval")
    args = parser.parse_args(argv)
    for name, path in write_report(args.sweep_dirs, args.out, n_boot=args.bootstrap).items():
        print(f"{name}: {path}")


if __name__ == "__main__":  # pragma: no cover
    headroom_main()
