"""A single-arena gymnasium env for users of other RL libraries: ``gymnasium.make("prism_rl/CrowdNav-v0")``.

``import gymnasium, prism_rl`` registers the id (gymnasium first: the core package never imports it),
and so does importing this module: ``gymnasium.make("prism_rl.gym_env:prism_rl/CrowdNav-v0")`` in any order.
Observations are a ``Dict`` with the policy keys of :mod:`prism_rl.keys` (``robot``,
``robot_velocity``, ``humans``, ``human_mask``, ``human_slot``, ``lidar``). ``info`` holds the
episode statistics (:data:`prism_rl.keys.EPISODE_STATS`: running values, final when the episode
ends), and with ``privileged_info=True`` also the per-agent ground truth ``agents_position``,
``agents_velocity``, ``agents_valid``, ``agents_id`` and ``agents_stiffness``, each ``[A, ...]``.

Every ``info`` value is finite or a documented sentinel, so two seeded runs compare equal
(gymnasium's ``check_env`` passes): ``min_human_distance`` is ``inf`` while no human has been
present (CrowdNavEnv: NaN), ``agents_stiffness`` is -1 for the robot and padding slots
(CrowdNavEnv: NaN), ``agents_id`` -1 for padding. A seeded ``reset`` restarts the episode count
the ids derive from, so it reproduces them as well as the scenario.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from prism_rl.sim import Scenario, World, make_config, sample_scenario

from prism_rl import _register_gymnasium, keys

_POLICY_KEYS = ("robot", "robot_velocity", "humans", "human_mask", "human_slot", "lidar")
_PRIVILEGED_KEYS = ("agents_position", "agents_velocity", "agents_valid", "agents_id", "agents_stiffness",
                    "agents_sees_robot")
#: the value of ``agents_stiffness`` in the robot's and the padding slots
NO_STIFFNESS = -1.0


class CrowdNavGymEnv(gymnasium.Env):
    """One arena of :class:`prism_rl.sim.World` behind the gymnasium API.

    Args:
        setting: a name of :data:`prism_rl.sim.SETTINGS`.
        scenarios: optional list of :class:`~prism_rl.sim.Scenario` replayed in order.
        render_mode: ``"rgb_array"`` for top-down PyBullet images, or None.
        privileged_info: also put the per-agent ground truth (positions, velocities, ids, true
            stiffness mu, who sees the robot) in ``info``; off by default, since a policy must not read it.
        **overrides: :class:`~prism_rl.sim.SimConfig` fields.

    Scenarios are drawn from ``self.np_random`` (gymnasium's generator: ``reset(seed=s)`` makes
    the following episodes reproducible); ``reset(options={"scenario": sc})`` plays one given
    :class:`~prism_rl.sim.Scenario`.

    Examples:
        >>> import gymnasium, prism_rl
        >>> env = gymnasium.make("prism_rl/CrowdNav-v0", setting="less_crowded")
        >>> obs, info = env.reset(seed=0)
        >>> obs["humans"].shape, sorted(info) == sorted(prism_rl.keys.EPISODE_STATS)
        ((14, 4), True)
        >>> env.close()
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, setting: str = "train", scenarios: list[Scenario] | None = None,
                 render_mode: str | None = None, privileged_info: bool = False, **overrides):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}; allowed: None, 'rgb_array'")
        if not isinstance(privileged_info, bool):
            raise ValueError(f"privileged_info={privileged_info!r} must be True or False")
        self.config = make_config(setting, **overrides)
        self.render_mode = render_mode
        self.privileged_info = privileged_info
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

    def _split(self):
        obs = self.world.observe()
        policy = {name: obs[name][0].astype(self.observation_space[name].dtype) for name in _POLICY_KEYS}
        info = {name: obs[name][0] for name in keys.EPISODE_STATS}
        if np.isnan(info["min_human_distance"]):
            info["min_human_distance"] = np.float64(np.inf)
        if self.privileged_info:
            info.update({name: obs[name][0] for name in _PRIVILEGED_KEYS})
            info["agents_stiffness"] = np.nan_to_num(info["agents_stiffness"], nan=NO_STIFFNESS)
        return policy, info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.world.restart_episode_count()
            self._cursor = 0
        scenario = (options or {}).get("scenario")
        if scenario is None and self.scenarios:
            scenario = self.scenarios[self._cursor % len(self.scenarios)]
            self._cursor += 1
        if scenario is None:
            scenario = sample_scenario(self.np_random, self.config)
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


# importing this module registers the id: gymnasium.make("prism_rl.gym_env:prism_rl/CrowdNav-v0") in any order
_register_gymnasium()
