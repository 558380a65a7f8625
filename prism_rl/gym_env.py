"""A single-arena gymnasium env for users of other RL libraries: ``gymnasium.make("prism_rl/CrowdNav-v0")``.

``import prism_rl`` registers the id (or use ``gymnasium.make("prism_rl:prism_rl/CrowdNav-v0")``).
Observations are a ``Dict`` with the policy keys of :mod:`prism_rl.keys` (``robot``,
``robot_velocity``, ``humans``, ``human_mask``, ``human_slot``, ``lidar``); ground truth
(``agents_*``) and the episode statistics are in ``info``.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from prism_rl.sim import Scenario, World, make_config, sample_scenario

_POLICY_KEYS = ("robot", "robot_velocity", "humans", "human_mask", "human_slot", "lidar")


class CrowdNavGymEnv(gymnasium.Env):
    """One arena of :class:`prism_rl.sim.World` behind the gymnasium API.

    Args:
        setting: a name of :data:`prism_rl.sim.SETTINGS`.
        scenarios: optional list of :class:`~prism_rl.sim.Scenario` replayed in order.
        render_mode: ``"rgb_array"`` for top-down PyBullet images, or None.
        **overrides: :class:`~prism_rl.sim.SimConfig` fields.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, setting: str = "train", scenarios: list[Scenario] | None = None,
                 render_mode: str | None = None, **overrides):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}; allowed: None, 'rgb_array'")
        self.config = make_config(setting, **overrides)
        self.render_mode = render_mode
        self.scenarios = list(scenarios) if scenarios else None
        self._cursor = 0
        self.world = World(self.config, 1)
        cfg, k = self.config, self.config.max_humans
        inf = np.float32(np.inf)
        self.observation_space = spaces.Dict({
            "robot": spaces.Box(-inf, inf, (5,), np.float32),
            "robot_velocity": spaces.Box(np.float32([-cfg.v_max, -cfg.w_max]), np.float32([cfg.v_max, cfg.w_max])),
            "humans": spaces.Box(-inf, inf, (k, 4), np.float32),
            "human_mask": spaces.MultiBinary(k),
            "human_slot": spaces.Box(-1, k, (k,), np.int64),
            "lidar": spaces.Box(0.0, cfg.lidar_range, (cfg.lidar_rays,), np.float32),
        })
        if cfg.action_space == "discrete":
            self.action_space = spaces.Discrete(9)
        else:
            self.action_space = spaces.Box(np.float32([-cfg.v_max, -cfg.w_max]), np.float32([cfg.v_max, cfg.w_max]))
        self._rng = np.random.default_rng()

    def _split(self):
        obs = self.world.observe()
        policy = {}
        for name in _POLICY_KEYS:
            value = obs[name][0]
            space = self.observation_space[name]
            policy[name] = value.astype(space.dtype)
        info = {name: value[0] for name, value in obs.items() if name not in _POLICY_KEYS}
        return policy, info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        scenario = (options or {}).get("scenario")
        if scenario is None and self.scenarios:
            scenario = self.scenarios[self._cursor % len(self.scenarios)]
            self._cursor += 1
        if scenario is None:
            scenario = sample_scenario(self._rng, self.config)
        self.world.reset([0], [scenario])
        return self._split()

    def step(self, action):
        if self.config.action_space == "discrete":
            if not self.action_space.contains(int(action)):
                raise ValueError(f"action={action!r} must be an integer in [0, 9)")
            arr = np.array([int(action)])
        else:
            arr = np.asarray(action, dtype=float).reshape(1, 2)
        out = self.world.step(arr)
        obs, info = self._split()
        return obs, float(out["reward"][0]), bool(out["terminated"][0]), bool(out["truncated"][0]), info

    def render(self):
        if self.render_mode == "rgb_array":
            return self.world.render(0)
        return None

    def close(self):
        self.world.close()
