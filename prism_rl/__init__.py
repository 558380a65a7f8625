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
