"""Console entry points: ``prism-eval`` (Hydra, ``conf/evaluate.yaml``) and ``prism-report``.

::

    prism-eval variant=prism seed=0 env=more_crowded render=true
    prism-eval -m variant=height,prism,oracle seed=0,1,2 env=train,less_crowded,more_crowded,less_constrained,more_constrained
    prism-report outputs/eval/table2 [--out DIR] [--runs DIR ...] [--ci-method t] [--bootstrap 4000]
"""

from __future__ import annotations

import argparse

from prism_rl import CONF_DIR

__all__ = ["CONF_DIR", "eval_main", "report_main"]


def eval_main() -> None:
    """``prism-eval``: one evaluation job per Hydra job (``-m`` for sweeps)."""
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import DictConfig, OmegaConf

    from prism_rl.eval.config import EvaluateConfig
    from prism_rl.eval.evaluate import evaluate

    @hydra.main(config_path=str(CONF_DIR), config_name="evaluate", version_base=None)
    def _main(dcfg: DictConfig) -> None:
        cfg = EvaluateConfig.from_dict(OmegaConf.to_container(dcfg, resolve=True))  # fails before any work
        evaluate(cfg, HydraConfig.get().runtime.output_dir, progress=True)

    _main()


def report_main(argv: list[str] | None = None) -> None:
    """``prism-report <sweep dir>``: Table 2 (Markdown, CSV, LaTeX) and learning curves (PNG)."""
    from prism_rl.eval.config import CIConfig, ReportConfig
    from prism_rl.eval.report import write_report

    defaults, ci = ReportConfig(), CIConfig()
    parser = argparse.ArgumentParser(prog="prism-report", description=report_main.__doc__)
    parser.add_argument("sweep_dir", help="directory holding prism-eval job directories (records.csv files)")
    parser.add_argument("--out", default=None, help="output directory (default: <sweep_dir>/report)")
    parser.add_argument("--runs", nargs="*", default=[],
                        help="training run directories (or their parents) for the learning curves; "
                             "by default the runs of the evaluated checkpoints")
    parser.add_argument("--ci-method", default=ci.method, help="hierarchical | t")
    parser.add_argument("--level", type=float, default=ci.level)
    parser.add_argument("--bootstrap", type=int, default=ci.bootstrap)
    parser.add_argument("--seed", type=int, default=ci.seed, help="bootstrap generator seed")
    parser.add_argument("--decimals", type=int, default=defaults.decimals)
    parser.add_argument("--no-curves", action="store_true", help="skip the learning curves")
    args = parser.parse_args(argv)
    config = ReportConfig(ci=CIConfig(level=args.level, method=args.ci_method, bootstrap=args.bootstrap,
                                      seed=args.seed), decimals=args.decimals)
    out = write_report(args.sweep_dir, args.out, config=config, run_dirs=args.runs, curves=not args.no_curves)
    for name, path in out.items():
        print(f"{name}: {path}")


if __name__ == "__main__":  # pragma: no cover
    eval_main()
