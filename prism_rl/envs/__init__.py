"""TorchRL environments of prism-rl."""

from prism_rl.envs.crowd_nav import CrowdNavEnv, make_env

__all__ = ["CrowdNavEnv", "make_env"]
