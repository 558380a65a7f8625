"""Gymnasium envs for users of other RL libraries: ``gymnasium.make("prism_rl/CrowdNav-v0")`` (one arena)
and ``gymnasium.make_vec("prism_rl/CrowdNav-v0", num_envs=N, vectorization_mode="vector_entry_point")``
(:class:`CrowdNavVectorEnv`: N arenas in one batched :class:`~prism_rl.sim.World`, the simulator
``CrowdNavEnv`` runs on, instead of N single-arena copies).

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
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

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
        self.observation_space, self.action_space = _spaces(self.config)

    def _split(self):
        return _split(self.world.observe(), 0, self.observation_space, self.privileged_info)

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


def _spaces(cfg) -> tuple[spaces.Dict, spaces.Space]:
    """One arena's observation and action spaces."""
    k = cfg.max_humans
    inf = np.float32(np.inf)
    observation = spaces.Dict({
        "robot": spaces.Box(-inf, inf, (5,), np.float32),
        "robot_velocity": spaces.Box(np.float32([-cfg.v_max, -cfg.w_max]), np.float32([cfg.v_max, cfg.w_max])),
        "humans": spaces.Box(-inf, inf, (k, 4), np.float32),
        "human_mask": spaces.MultiBinary(k),
        "human_slot": spaces.Box(-1, k, (k,), np.int64),
        "lidar": spaces.Box(0.0, cfg.lidar_range, (cfg.lidar_rays,), np.float32),
    })
    if cfg.action_space == "discrete":
        action = spaces.Discrete(9)
    else:
        action = spaces.Box(np.float32([-cfg.v_max, -cfg.w_max]), np.float32([cfg.v_max, cfg.w_max]))
    return observation, action


def _split(obs, i: int, observation_space, privileged: bool):
    """Arena ``i``'s observation and ``info`` from :meth:`World.observe` arrays."""
    policy = {name: obs[name][i].astype(observation_space[name].dtype) for name in _POLICY_KEYS}
    info = {name: obs[name][i] for name in keys.EPISODE_STATS}
    if np.isnan(info["min_human_distance"]):
        info["min_human_distance"] = np.float64(np.inf)
    if privileged:
        info.update({name: obs[name][i] for name in _PRIVILEGED_KEYS})
        info["agents_stiffness"] = np.nan_to_num(info["agents_stiffness"], nan=NO_STIFFNESS)
    return policy, info


class CrowdNavVectorEnv(VectorEnv):
    """``num_envs`` arenas of one batched :class:`prism_rl.sim.World` behind gymnasium's vector API:
    ``gymnasium.make_vec("prism_rl/CrowdNav-v0", num_envs=N, vectorization_mode="vector_entry_point")``.

    The same episodes as ``vectorization_mode="sync"`` over :class:`CrowdNavGymEnv` (tested:
    observations, rewards, flags and infos equal step for step), one simulator call per step for all
    arenas. Arena ``i`` draws its scenarios from gymnasium's generator of seed ``seed + i``
    (``reset(seed=[s0, s1, ...])``: one seed each); autoreset is gymnasium's ``NEXT_STEP`` (the step
    after an episode ends resets that arena, reward 0, and ignores its action). ``info`` holds each
    key of :class:`CrowdNavGymEnv`'s ``info`` as an ``[N]`` array, with the ``_<key>`` masks.

    Args: ``num_envs`` and those of :class:`CrowdNavGymEnv` (``setting``, ``render_mode``,
    ``privileged_info``, :class:`~prism_rl.sim.SimConfig` overrides).

    Examples:
        >>> import gymnasium, prism_rl.gym_env
        >>> envs = gymnasium.make_vec("prism_rl/CrowdNav-v0", num_envs=3, vectorization_mode="vector_entry_point")
        >>> obs, info = envs.reset(seed=0)
        >>> obs["humans"].shape, info["success"].shape
        ((3, 14, 4), (3,))
        >>> envs.close()
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, setting: str = "train", render_mode: str | None = None,
                 privileged_info: bool = False, **overrides):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} must be an integer >= 1")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}; allowed: None, 'rgb_array'")
        if not isinstance(privileged_info, bool):
            raise ValueError(f"privileged_info={privileged_info!r} must be True or False")
        self.config = make_config(setting, **overrides)
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.privileged_info = privileged_info
        self.world = World(self.config, self.num_envs)
        self.single_observation_space, self.single_action_space = _spaces(self.config)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def _seed(self, seed) -> None:
        if seed is None:
            return
        seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, (int, np.integer)) else list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"reset(seed=...) needs one seed per env ({self.num_envs}), got {len(seeds)}")
        self._rngs = [seeding.np_random(int(s))[0] for s in seeds]
        self.world.restart_episode_count()

    def _reset_envs(self, env_ids) -> None:
        self.world.reset(env_ids, [sample_scenario(self._rngs[i], self.config) for i in env_ids])

    def _outputs(self):
        obs = self.world.observe()
        parts = [_split(obs, i, self.single_observation_space, self.privileged_info) for i in range(self.num_envs)]
        observation = {name: np.stack([p[0][name] for p in parts]) for name in _POLICY_KEYS}
        info: dict = {}
        for name in parts[0][1]:
            info[name] = np.stack([np.asarray(p[1][name]) for p in parts])
            info[f"_{name}"] = np.ones(self.num_envs, dtype=bool)
        return observation, info

    def reset(self, *, seed=None, options: dict | None = None):
        if options:
            raise ValueError(f"reset(options={options!r}): CrowdNavVectorEnv takes no options")
        self._seed(seed)
        self._reset_envs(np.arange(self.num_envs))
        self._autoreset[:] = False
        return self._outputs()

    def step(self, actions):
        n = self.num_envs
        if self.config.action_space == "discrete":
            arr = np.asarray(actions).reshape(-1)
            if arr.shape != (n,) or not np.issubdtype(arr.dtype, np.integer) or arr.min() < 0 or arr.max() > 8:
                raise ValueError(f"actions must be {n} integers in [0, 9), got {np.asarray(actions).tolist()}")
            arr = arr.astype(np.int64)
        else:
            arr = np.asarray(actions, dtype=float)
            if arr.shape != (n, 2) or not np.isfinite(arr).all():
                raise ValueError(f"actions must have shape [{n}, 2] (v, omega), finite, got {list(arr.shape)}")
        out = self.world.step(arr)  # every arena moves; the ones due for their autoreset are reset below
        reward = out["reward"].astype(np.float64)
        terminated, truncated = out["terminated"].copy(), out["truncated"].copy()
        due = np.flatnonzero(self._autoreset)
        if due.size:
            self._reset_envs(due)
            reward[due] = 0.0
            terminated[due] = truncated[due] = False
        self._autoreset = terminated | truncated
        observation, info = self._outputs()
        return observation, reward, terminated, truncated, info

    def render(self):
        if self.render_mode == "rgb_array":
            return tuple(self.world.render(i) for i in range(self.num_envs))
        return None

    def close(self, **kwargs):
        self.world.close()


# importing this module registers the id: gymnasium.make("prism_rl.gym_env:prism_rl/CrowdNav-v0") in any order
_register_gymnasium()
