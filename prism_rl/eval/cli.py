"""``prism-eval``: one evaluation job per Hydra job (``conf/evaluate.yaml``; ``-m`` for sweeps).

::

    prism-eval variant=prism seed=0 env=more_crowded render=true
    prism-eval -m variant=height,prism,oracle seed=0,1,2 env=train,less_crowded,more_crowded,less_constrained,more_constrained

The job itself is :func:`prism_rl.eval.evaluate.evaluate`; ``prism-report`` is :func:`prism_rl.eval.report.main`.
"""

from __future__ import annotations

from pathlib import Path

from prism_rl import CONF_DIR

__all__ = ["CONF_DIR", "eval_main"]


def _validate_eval(values: dict, job_dir: Path | None):
    """The whole ``prism-eval`` config, the job directory it would write (never another job's, never
    one in use) and the checkpoint it reads (:func:`~prism_rl.eval.evaluate.check_checkpoint`: it
    loads, it holds the policy ``variant`` and ``seed`` name, its encoder matches)."""
    from prism_rl.eval.config import EvaluateConfig
    from prism_rl.eval.evaluate import check_checkpoint, check_job_dir

    cfg = EvaluateConfig.from_dict(values)
    if job_dir is not None:
        check_job_dir(cfg, job_dir)
    check_checkpoint(cfg)
    return cfg


def eval_main(argv: list[str] | None = None) -> None:
    """``prism-eval``: one evaluation job per Hydra job (``-m`` for sweeps); every job's config is
    checked before Hydra writes anything (:func:`prism_rl.launch.hydra_app`)."""
    from prism_rl.eval.evaluate import evaluate
    from prism_rl.invocation import invoked_as
    from prism_rl.launch import hydra_app
    from prism_rl.validation import check_device

    hydra_app(invoked_as("eval", "prism-eval"), "evaluate", _validate_eval,
              lambda cfg, job_dir: evaluate(cfg, job_dir, progress=True),
              argv, job_name="cli", check_machine=lambda cfg: check_device(cfg.device))


if __name__ == "__main__":  # pragma: no cover
    eval_main()
