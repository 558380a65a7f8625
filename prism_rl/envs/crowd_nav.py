"""``CrowdNavEnv``: the natively batched TorchRL environment over :class:`prism_rl.sim.World`.

The env is the only place that turns simulator arrays into TensorDicts. Keys and shapes are the
public contract in :mod:`prism_rl.keys`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from prism_rl import keys
from prism_rl.sim import Scenario, SimConfig, World, make_config, sample_scenario
from prism_rl.validation import ConfigError

_OBS_FIELDS = ("robot", "robot_velocity", "humans", "human_mask", "human_slot", "lidar", "time_left")
_AGENT_FIELDS = ("position", "velocity", "valid", "observed", "id")
#: the ground-truth agent fields added by ``privileged=True``
_PRIVILEGED_FIELDS = ("stiffness", "sees_robot")


class CrowdNavEnv(EnvBase):
    """Robot navigation through an ORCA crowd among furniture, ``batch_size=[num_envs]``.

    Args:
        num_envs: number of independent arenas simulated together (``N``).
        setting: one of ``train``, ``less_crowded``, ``more_crowded``, ``less_constrained``,
            ``more_constrained`` (human / box count ranges, see :data:`prism_rl.sim.SETTINGS`).
        seed: seeds every env's scenario stream (env ``i`` draws from its own generator); ``None``
            draws fresh entropy.
        device: torch device of the output tensors (the simulator runs on the CPU).
        scenarios: optional list of :class:`~prism_rl.sim.Scenario` replayed exactly, cycled in order
            over successive resets (env order within one reset call); each is checked against this
            env first (:meth:`~prism_rl.sim.Scenario.check`: counts within the slots, inside the
            arena, clear of boxes), a problem naming ``scenarios[i].<field>``.
        privileged: also output the ground truth no robot perceives, ``("agents", "stiffness")``
            (the true mu) and ``("agents", "sees_robot")`` (:data:`prism_rl.keys.PRIVILEGED_KEYS`);
            off by default, so a policy that flattens the observation cannot train on them. The
            oracle / vis policy variants, the dataset builder and the headroom probe ask for it.
        **overrides: any :class:`~prism_rl.sim.SimConfig` field, e.g. ``lidar_rays=90``,
            ``action_space="continuous"``, ``robot_visible_fraction=0.2``.

    Actions: ``Categorical(9)`` by default, index ``i`` changes ``(v, omega)`` by
    ``(action_dv[i // 3], action_dw[i % 3])`` (4 keeps the velocity, 7 speeds up straight);
    ``action_space="continuous"`` takes ``[N, 2]`` ``(v, omega)`` directly.

    Examples:
        >>> from prism_rl.envs import CrowdNavEnv
        >>> env = CrowdNavEnv(num_envs=4, setting="train", seed=0)
        >>> td = env.rollout(10, break_when_any_done=False)
        >>> td["next", "observation", "humans"].shape
        torch.Size([4, 10, 14, 4])
        >>> ("agents", "stiffness") in td.keys(True)  # ground truth only with privileged=True
        False
        >>> env.close()
    """

    batch_locked = True

    def __init__(
        self,
        num_envs: int = 1,
        setting: str = "train",
        seed: int | None = None,
        device: str | torch.device = "cpu",
        scenarios: Sequence[Scenario] | None = None,
        privileged: bool = False,
        **overrides,
    ):
        if not isinstance(privileged, (bool, np.bool_)):
            raise ConfigError(f"privileged={privileged!r} must be true or false")
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ConfigError(f"num_envs={num_envs!r} must be an integer >= 1")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ConfigError(f"seed={seed!r} must be null or an integer >= 0")
        try:
            device = torch.device(device)
        except (RuntimeError, TypeError):
            raise ConfigError(f"device={device!r} unknown; allowed: cpu, cuda, cuda:<index>") from None
        if device.type == "cuda":
            from prism_rl.validation import check_device

            check_device(str(device))  # MachineError naming the device, not torch's AssertionError
        self.config: SimConfig = make_config(setting, **overrides)
        if scenarios is not None:
            scenarios = list(scenarios)
            if not scenarios:
                raise ValueError("scenarios must be None or a non-empty list of Scenario")
            for i, s in enumerate(scenarios):
                if not isinstance(s, Scenario):
                    raise TypeError(f"scenarios must hold prism_rl.sim.Scenario objects, got {type(s).__name__}")
                s.check(self.config, f"scenarios[{i}]")  # fits the env's slots and arena, clear of boxes
        super().__init__(device=device, batch_size=torch.Size([int(num_envs)]))
        self.num_envs = int(num_envs)
        self.privileged = bool(privileged)
        self.scenarios = scenarios
        self._scenario_cursor = 0
        #: per env, the Scenario being played and (when replaying ``scenarios``) its list index (-1 otherwise)
        self.current_scenarios: list[Scenario | None] = [None] * int(num_envs)
        self.scenario_index = np.full(int(num_envs), -1, dtype=np.int64)
        self.world = World(self.config, self.num_envs)
        self._make_specs()
        self._set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        cfg, n, k = self.config, self.num_envs, self.config.max_humans
        a, r = k + 1, cfg.lidar_rays
        dev = self.device
        f32 = torch.float32
        observation = Composite(
            robot=Unbounded(shape=(n, 5), dtype=f32, device=dev),
            robot_velocity=Bounded(low=torch.tensor([-cfg.v_max, -cfg.w_max]).expand(n, 2),
                                   high=torch.tensor([cfg.v_max, cfg.w_max]).expand(n, 2),
                                   shape=(n, 2), dtype=f32, device=dev),
            humans=Unbounded(shape=(n, k, 4), dtype=f32, device=dev),
            human_mask=Binary(n=k, shape=(n, k), dtype=torch.bool, device=dev),
            human_slot=Bounded(low=-1, high=k, shape=(n, k), dtype=torch.int64, device=dev),
            lidar=Bounded(low=0.0, high=cfg.lidar_range, shape=(n, r), dtype=f32, device=dev),
            time_left=Bounded(low=0.0, high=1.0, shape=(n, 1), dtype=f32, device=dev),
            shape=(n,), device=dev,
        )
        agents = Composite(
            position=Unbounded(shape=(n, a, 2), dtype=f32, device=dev),
            velocity=Unbounded(shape=(n, a, 2), dtype=f32, device=dev),
            valid=Binary(n=a, shape=(n, a), dtype=torch.bool, device=dev),
            observed=Binary(n=a, shape=(n, a), dtype=torch.bool, device=dev),
            id=Unbounded(shape=(n, a), dtype=torch.int64, device=dev),
            shape=(n,), device=dev,
        )
        if self.privileged:
            agents["stiffness"] = Unbounded(shape=(n, a), dtype=f32, device=dev)
            agents["sees_robot"] = Binary(n=a, shape=(n, a), dtype=torch.bool, device=dev)
        episode = Composite(
            {name: Binary(n=1, shape=(n, 1), dtype=torch.bool, device=dev) for name in keys.EPISODE_OUTCOMES}
            | {name: Unbounded(shape=(n, 1), dtype=f32, device=dev) for name in keys.EPISODE_METRICS},
            shape=(n,), device=dev,
        )
        self.observation_spec = Composite(
            {keys.OBSERVATION: observation, keys.AGENTS: agents, keys.EPISODE: episode}, shape=(n,), device=dev
        )
        if cfg.action_space == "discrete":
            self.action_spec = Categorical(n=9, shape=(n,), dtype=torch.int64, device=dev)
        else:
            self.action_spec = Bounded(
                low=torch.tensor([-cfg.v_max, -cfg.w_max]).expand(n, 2),
                high=torch.tensor([cfg.v_max, cfg.w_max]).expand(n, 2), shape=(n, 2), dtype=f32, device=dev,
            )
        self.reward_spec = Unbounded(shape=(n, 1), dtype=f32, device=dev)
        self.done_spec = Composite(
            {name: Categorical(n=2, shape=(n, 1), dtype=torch.bool, device=dev)
             for name in (keys.DONE, keys.TERMINATED, keys.TRUNCATED)},
            shape=(n,), device=dev,
        )

    # ------------------------------------------------------------------- seed
    #: SimConfig fields read only when an episode's scenario is drawn (:meth:`set_scenario_fields`)
    SCENARIO_FIELDS = ("goal_distance", "robot_visible_fraction")

    def set_scenario_fields(self, **values) -> None:
        """Change :data:`SCENARIO_FIELDS` of ``self.config`` (a training curriculum): each env's next
        drawn episode uses them, the episodes in progress keep theirs. The new config is validated
        as a whole first (a bad value raises :class:`~prism_rl.validation.ConfigError`, nothing
        changed); an env replaying a fixed ``scenarios`` list is refused (its episodes are not drawn)."""
        unknown = sorted(set(values) - set(self.SCENARIO_FIELDS))
        if unknown:
            raise ConfigError(f"{', '.join(unknown)}: not a field a running env can change; allowed: "
                              f"{', '.join(self.SCENARIO_FIELDS)}")
        if self.scenarios is not None:
            raise ValueError("this env replays a fixed scenarios list: its episodes are not drawn from the config")
        if "goal_distance" in values:
            values["goal_distance"] = tuple(float(v) for v in values["goal_distance"])
        self.config = dataclasses.replace(self.config, **values)  # SimConfig.__post_init__ validates
        self.world.cfg = self.config  # the world reads neither field; one config for both

    def _set_seed(self, seed: int | None) -> None:
        """Give env ``i`` its own scenario generator, spawned from ``seed``; restart the replay
        cursor and the episode count agent ids derive from (a re-seeded env replays its ids too)."""
        self._seed = seed
        children = np.random.SeedSequence(seed).spawn(self.num_envs)
        self._rngs = [np.random.default_rng(c) for c in children]
        self._scenario_cursor = 0
        self.world.restart_episode_count()

    def _next_scenario(self, i: int) -> Scenario:
        """The next scenario for env ``i``: the replay list in order (a global cursor), else env ``i``'s sampler.

        Replaying N scenarios, the first N resets play each exactly once whatever the policy, so
        evaluations of different policies see the same episodes (``scenario_index`` tells which).
        """
        if self.scenarios is not None:
            self.scenario_index[i] = self._scenario_cursor
            sc = self.scenarios[self._scenario_cursor % len(self.scenarios)]
            self._scenario_cursor += 1
        else:
            sc = sample_scenario(self._rngs[i], self.config)
        self.current_scenarios[i] = sc
        return sc

    # ------------------------------------------------------------ conversion
    def _as_tensordict(self, obs: dict[str, np.ndarray], extra: dict | None = None) -> TensorDict:
        dev, n = self.device, self.num_envs

        def t(x, dtype=torch.float32):
            return torch.as_tensor(x, dtype=dtype).to(dev)

        observation = {name: t(obs[name]) for name in ("robot", "robot_velocity", "humans", "lidar")}
        observation["human_mask"] = t(obs["human_mask"], torch.bool)
        observation["human_slot"] = t(obs["human_slot"], torch.int64)
        observation["time_left"] = t(obs["time_left"][:, None])
        agents = {
            "position": t(obs["agents_position"]),
            "velocity": t(obs["agents_velocity"]),
            "valid": t(obs["agents_valid"], torch.bool),
            "observed": t(obs["agents_observed"], torch.bool),
            "id": t(obs["agents_id"], torch.int64),
        }
        if self.privileged:
            agents["stiffness"] = t(obs["agents_stiffness"])
            agents["sees_robot"] = t(obs["agents_sees_robot"], torch.bool)
        episode = {name: t(obs[name][:, None], torch.bool) for name in keys.EPISODE_OUTCOMES}
        episode |= {name: t(obs[name][:, None]) for name in keys.EPISODE_METRICS}
        source = {keys.OBSERVATION: observation, keys.AGENTS: agents, keys.EPISODE: episode}
        if extra:
            source.update(extra)
        return TensorDict(source, batch_size=[n], device=dev)

    # ------------------------------------------------------------------ reset
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:
            env_ids = np.arange(self.num_envs)
        else:
            env_ids = np.flatnonzero(reset.reshape(self.num_envs, -1).any(-1).cpu().numpy())
        self.world.reset(env_ids, [self._next_scenario(int(i)) for i in env_ids])
        false = torch.zeros(self.num_envs, 1, dtype=torch.bool, device=self.device)
        return self._as_tensordict(
            self.world.observe(), {keys.DONE: false, keys.TERMINATED: false.clone(), keys.TRUNCATED: false.clone()}
        )

    # ------------------------------------------------------------------- step
    def _check_action(self, action: torch.Tensor) -> np.ndarray:
        n = self.num_envs
        if self.config.action_space == "discrete":
            if action.shape != (n,):
                raise ValueError(f"action must have shape [{n}] (discrete indices in [0, 9)), got {list(action.shape)}")
            arr = action.detach().cpu().numpy().astype(np.int64)
            if arr.min() < 0 or arr.max() > 8:
                raise ValueError(f"action indices must lie in [0, 9), got min {arr.min()} max {arr.max()}")
            return arr
        if action.shape != (n, 2):
            raise ValueError(f"action must have shape [{n}, 2] (v, omega) for action_space='continuous', "
                             f"got {list(action.shape)}")
        arr = action.detach().cpu().numpy().astype(np.float64)
        if not np.isfinite(arr).all():
            raise ValueError("action holds non-finite values")
        return arr

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = self._check_action(tensordict.get(keys.ACTION))
        out = self.world.step(action)
        dev = self.device
        terminated = torch.as_tensor(out["terminated"][:, None]).to(dev)
        truncated = torch.as_tensor(out["truncated"][:, None]).to(dev)
        extra = {
            keys.REWARD: torch.as_tensor(out["reward"][:, None], dtype=torch.float32).to(dev),
            keys.TERMINATED: terminated,
            keys.TRUNCATED: truncated,
            keys.DONE: terminated | truncated,
        }
        return self._as_tensordict(self.world.observe(), extra)

    # ---------------------------------------------------------------- extras
    def render(self, env_index: int = 0, width: int = 256, height: int = 256) -> np.ndarray:
        """Top-down RGB image ``[height, width, 3]`` uint8 of one env (PyBullet camera)."""
        if not 0 <= env_index < self.num_envs:
            raise IndexError(f"env_index={env_index} out of range [0, {self.num_envs})")
        return self.world.render(env_index, width, height)

    def close(self, *, raise_if_closed: bool = True) -> None:
        if getattr(self, "world", None) is not None:
            self.world.close()
        super().close(raise_if_closed=raise_if_closed)


def make_env(env_cfg, num_envs: int = 1, seed: int | None = None, device: str = "cpu", **kwargs) -> CrowdNavEnv:
    """``CrowdNavEnv`` from a ``conf/env/*.yaml`` mapping (``setting`` plus ``SimConfig`` overrides).

    Examples:
        >>> env = make_env({"setting": "less_crowded", "lidar_rays": 90}, num_envs=2, seed=0)
        >>> env.config.num_humans, env.config.lidar_rays
        ((0, 4), 90)
        >>> env.close()
    """
    values = dict(env_cfg)
    setting = values.pop("setting", "train")
    return CrowdNavEnv(num_envs=num_envs, setting=setting, seed=seed, device=device, **values, **kwargs)
