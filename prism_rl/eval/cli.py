"""``prism-eval``: one evaluation job per Hydra job (``conf/evaluate.yaml``; ``-m`` for sweeps).

::

    prism-eval variant=prism seed=0 env=more_crowded render=true
    prism-eval -m variant=height,prism,oracle seed=0,1,2 env=train,less_crowded,more_crowded,less_constrained,more_constrained

The job itself is :func:`prism_rl.eval.evaluate.evaluate`; ``prism-report`` is :func:`prism_rl.eval.report.main`.
"""

from __future__ import annotations

from prism_rl import CONF_DIR

__all__ = ["CONF_DIR", "eval_main"]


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


if __name__ == "__main__":  # pragma: no cover
    eval_main()
