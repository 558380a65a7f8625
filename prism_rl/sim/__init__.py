"""Crowd simulator: numpy, PyBullet and ORCA (pyrvo); no torch.

Examples:
    >>> import numpy as np
    >>> from prism_rl.sim import Scenario, World, make_config, sample_scenario
    >>> cfg = make_config("train")
    >>> sc = sample_scenario(np.random.default_rng(0), cfg)
    >>> world = World(cfg, num_envs=1)
    >>> world.reset([0], [sc])
    >>> out = world.step(np.array([7]))
    >>> world.observe()["lidar"].shape
    (1, 180)
    >>> world.close()
"""

from prism_rl.sim.config import ACTION_SPACES, REGIMES, SETTINGS, SimConfig, config_from_mapping, make_config
from prism_rl.sim.crowd import Crowd, orca_parameters
from prism_rl.sim.scenario import (PlacementError, Scenario, check_placeable, env_config, place_boxes, sample_scenario,
                                   wall_boxes)
from prism_rl.sim.world import OUTCOMES, World

__all__ = [
    "ACTION_SPACES", "REGIMES", "SETTINGS", "SimConfig", "make_config", "config_from_mapping", "Crowd", "orca_parameters", "PlacementError", "check_placeable", "env_config",
    "Scenario", "place_boxes", "sample_scenario", "wall_boxes", "OUTCOMES", "World",
]
