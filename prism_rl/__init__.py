"""prism-rl: PRISM social robot navigation as a TorchRL extension.

Subpackages: ``sim`` (numpy/PyBullet/ORCA simulator, no torch), ``envs`` (TorchRL env),
``transforms`` (PRISM TensorDict transforms), ``models``, ``objectives``, ``data``, ``train``, ``eval``.
Keys of the public TensorDict contract live in :mod:`prism_rl.keys`.

Importing this package imports nothing beyond the standard library: ``import prism_rl.transforms``
needs only the core dependencies (torch, torchrl, tensordict, numpy, numba), never pybullet, pyrvo,
Hydra or gymnasium (``tests/test_packaging.py`` checks it). The configs (:func:`config_dir`) and their
OmegaConf resolvers (:func:`register_resolvers`) are looked up when a command needs them.
"""

import sys
from pathlib import Path

__version__ = "0.1.0"

# (CONF_DIR, read lazily, is left out: a star import must not need omegaconf)
__all__ = ["__version__", "config_dir", "checkout_root", "register_resolvers", "regime_tag", "env_tag"]


def checkout_root() -> Path | None:
    """The source checkout this package is imported from (an editable install or ``PYTHONPATH``):
    the folder holding ``pyproject.toml``, ``prism_rl/`` and ``conf/``; None for an installed wheel."""
    root = Path(__file__).resolve().parents[1]
    if (root / "pyproject.toml").is_file() and (root / "conf").is_dir():
        return root
    return None


def config_dir() -> Path:
    """The Hydra config tree every command reads: the package data ``prism_rl.conf``, which is the
    repository's top-level ``conf/`` (mapped into the wheel; an editable install reads ``conf/`` in
    place). An editable install made before that mapping finds the checkout's ``conf/`` directly.

    Raises:
        FileNotFoundError: neither is there (a broken install), naming both places looked at.
    """
    from importlib import resources

    try:
        packaged = Path(str(resources.files("prism_rl.conf")))
    except ModuleNotFoundError:
        packaged = None
    if packaged is not None and (packaged / "train.yaml").is_file():
        return packaged
    root = checkout_root()
    if root is not None and (root / "conf" / "train.yaml").is_file():
        return root / "conf"
    raise FileNotFoundError(f"prism-rl's configs are missing: no train.yaml in the package data prism_rl.conf "
                            f"({packaged}) nor in a source checkout's conf/ (reinstall prism-rl)")


def __getattr__(name: str):
    # CONF_DIR, read lazily: config_dir(), with the configs' resolvers registered, so code that composes
    # the configs with Hydra's compose API (initialize_config_dir(str(CONF_DIR))) resolves them
    if name == "CONF_DIR":
        register_resolvers()
        return config_dir()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _register_gymnasium() -> None:
    """Register ``prism_rl/CrowdNav-v0`` (a single env for other RL libraries) with gymnasium."""
    import gymnasium

    if "prism_rl/CrowdNav-v0" not in gymnasium.registry:
        gymnasium.register(id="prism_rl/CrowdNav-v0", entry_point="prism_rl.gym_env:CrowdNavGymEnv",
                           vector_entry_point="prism_rl.gym_env:CrowdNavVectorEnv")


# gymnasium is no core dependency: the id is registered here when gymnasium is already imported
# (``import gymnasium, prism_rl``), and by ``prism_rl.gym_env`` itself
# (``gymnasium.make("prism_rl.gym_env:prism_rl/CrowdNav-v0")`` in any order)
if "gymnasium" in sys.modules:
    _register_gymnasium()


def regime_tag(name, regime) -> str:
    """``name`` in the default regime, ``<name>_<regime>`` in another (run, sweep and dataset names)."""
    return str(name) if regime in (None, "", "default") else f"{name}_{regime}"


def env_tag(env) -> str:
    """``<setting>[_<regime>][_vis<fraction>][_goal<min>-<max>]`` of an env mapping: its setting, its regime
    and the visibility / goal-distance overrides it sets explicitly (a regime's own values go by its name)."""
    from omegaconf import DictConfig, OmegaConf

    values = OmegaConf.to_container(env, resolve=True) if isinstance(env, DictConfig) else dict(env)
    tag = regime_tag(values.get("setting", "train"), values.get("regime"))
    if values.get("robot_visible_fraction") is not None:
        tag += f"_vis{float(values['robot_visible_fraction']):g}"
    if values.get("goal_distance") is not None:
        lo, hi = values["goal_distance"]
        tag += f"_goal{float(lo):g}-{float(hi):g}"
    return tag


def register_resolvers() -> None:
    """Register the OmegaConf resolvers the Hydra configs under ``conf/`` use (``${regime_tag:...}``, ...);
    every command that composes them calls this first (idempotent)."""
    from omegaconf import OmegaConf

    resolvers = {
        "regime_tag": regime_tag,
        "env_tag": env_tag,
        # Hydra's parser reads the bare word `true` as a boolean: crowd_model=true names the model "true"
        "crowd_model_name": lambda v: "true" if v is True else str(v),
    }
    for name, fn in resolvers.items():
        if not OmegaConf.has_resolver(name):
            OmegaConf.register_new_resolver(name, fn)


# omegaconf imported by someone else already (Hydra, a test): the resolvers cost nothing to register now
if "omegaconf" in sys.modules:
    register_resolvers()
