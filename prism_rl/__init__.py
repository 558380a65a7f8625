"""prism-rl: PRISM social robot navigation as a TorchRL extension.

Subpackages: ``sim`` (numpy/PyBullet/ORCA simulator, no torch), ``envs`` (TorchRL env),
``transforms`` (PRISM TensorDict transforms), ``models``, ``objectives``, ``data``, ``train``, ``eval``.
Keys of the public TensorDict contract live in :mod:`prism_rl.keys`.
"""

from pathlib import Path

__version__ = "0.1.0"

#: the Hydra config tree ``conf/`` at the repository root (an editable install reads it in place)
CONF_DIR = Path(__file__).resolve().parents[1] / "conf"


def _register_gymnasium() -> None:
    """Register ``prism_rl/CrowdNav-v0`` (a single env for other RL libraries) with gymnasium."""
    import gymnasium

    if "prism_rl/CrowdNav-v0" not in gymnasium.registry:
        gymnasium.register(id="prism_rl/CrowdNav-v0", entry_point="prism_rl.gym_env:CrowdNavGymEnv")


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


def _register_resolvers() -> None:
    """OmegaConf resolvers the Hydra configs under ``conf/`` use (``${regime_tag:...}``, ...)."""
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


_register_resolvers()
