"""The console scripts of ``[project.scripts]``: each runs its command's ``main``, and a command whose
optional dependencies are not installed says in one line which extra installs them (``pip install
prism-rl`` is the core alone: transforms, models, keys) instead of ending in a traceback.
"""

from __future__ import annotations

import importlib
import importlib.util

__all__ = ["EXTRAS", "run"]

#: optional top-level module -> the extra a command asks for (``train`` holds ``sim``; ray: ``collector=ray``)
EXTRAS = {
    "pybullet": "train", "pyrvo": "train", "gymnasium": "train",
    "hydra": "train", "omegaconf": "train", "tensorboard": "train", "tqdm": "train", "matplotlib": "train",
    "scipy": "train", "sklearn": "train",
    "ray": "distributed",
}


def run(prog: str, target: str) -> None:
    """Import ``target`` (``module:function``) and call it; a missing optional dependency exits with
    ``<prog>: needs <module> ... pip install 'prism-rl[<extra>]'`` (any other error propagates)."""
    module, _, name = target.partition(":")
    try:
        getattr(importlib.import_module(module), name)()
    except ModuleNotFoundError as err:
        missing = (err.name or "").split(".")[0]
        if missing not in EXTRAS or importlib.util.find_spec(missing) is not None:
            raise
        extra = EXTRAS[missing]
        raise SystemExit(f"{prog}: needs {missing}, which is not installed; it comes with prism-rl's '{extra}' "
                         f"extra: pip install 'prism-rl[{extra}]'") from None


def prism_rl() -> None:
    run("prism-rl", "prism_rl.cli:main")


def prism_build_interactions() -> None:
    run("prism-build-interactions", "prism_rl.data.interactions:main")


def prism_train_encoder() -> None:
    run("prism-train-encoder", "prism_rl.train.encoder:main")


def prism_encoder_report() -> None:
    run("prism-encoder-report", "prism_rl.eval.table1:main")


def prism_train() -> None:
    run("prism-train", "prism_rl.train.ppo:main")


def prism_eval() -> None:
    run("prism-eval", "prism_rl.eval.cli:eval_main")


def prism_report() -> None:
    run("prism-report", "prism_rl.eval.report:main")
