"""``prism-train``'s configs: what ``conf/train.yaml`` and its ``env`` / ``policy`` / ``ppo`` groups mean.

The dataclasses here hold every default: :class:`TrainConfig` (with :class:`PPOConfig`,
:class:`PeriodicEvalConfig`, :class:`EncoderRef` and :class:`~prism_rl.models.height.HeightConfig`)
is registered in Hydra's ``ConfigStore`` as the schema ``schema/train`` (``schema/ppo`` and
``schema/policy`` for the groups), which ``conf/train.yaml`` names first in its defaults list
(``schema/train@_here_``; the group files name theirs ``optional``); the YAML files hold only what
differs from these defaults. ``prism-train --cfg job`` shows every field.

:meth:`TrainConfig.from_dict` builds and validates a resolved Hydra mapping before any work is done;
every error names the field, the value and the allowed values, and validation never changes the
config it checks. What follows from a config (the LiDAR size, the style dimension, the simulator
config) is :func:`resolve`'s :class:`ResolvedTrainConfig`, which the trainer reads.
:func:`compose_config` composes ``conf/train.yaml`` with overrides outside Hydra's entry point
(benchmarks, tests).
"""

from __future__ import annotations

import dataclasses
import inspect
import re
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

from prism_rl import config_dir, register_resolvers
from prism_rl.loggers import LOGGERS
from prism_rl.models.height import HeightConfig, min_lidar_rays
from prism_rl.validation import Checker, ConfigError, UnknownFieldError, from_mapping, normalize, register_schema

__all__ = ["PPOConfig", "PeriodicEvalConfig", "EvalConfig", "EncoderRef", "CurriculumConfig", "TrainConfig",
           "ResolvedTrainConfig", "resolve", "compose_config", "register_schemas", "LR_SCHEDULES",
           "LOSS_CRITIC_TYPES", "LOGGERS", "VALUE_ESTIMATES", "TIME_LIMITS", "COLLECTORS", "RESUME_MODES"]

LR_SCHEDULES = ("linear", "constant")
LOSS_CRITIC_TYPES = ("l2", "l1", "smooth_l1")
VALUE_ESTIMATES = ("collected", "recompute")
#: ``ppo.time_limit``: how a timeout (a truncated episode) enters the value targets
TIME_LIMITS = ("bootstrap", "terminal")
COLLECTORS = ("sync", "async", "multi", "ray")
#: ``resume``: false (a fresh run; an existing checkpoint is an error), true (continue; a missing
#: checkpoint is an error), ``auto`` (continue when there is a checkpoint, else start fresh)
RESUME_MODES = (False, True, "auto")


@dataclass
class PPOConfig:
    """PPO settings (``conf/ppo/*.yaml``; the YAML comments explain each preset value).

    Attributes:
        num_envs: ``N`` environments simulated together (one natively batched env).
        rollout_steps: ``T`` steps per env per update; ``frames_per_batch = N * T``.
        epochs: passes over each batch.
        minibatches: minibatches per epoch; each holds ``N / minibatches`` whole env rows (sequences
            of length ``T``, as recurrent PPO needs). Must divide ``num_envs``.
        lr: Adam learning rate (> 0). ``adam_eps``: Adam epsilon.
        lr_schedule: ``linear`` (decay to ``lr * lr_final_fraction`` at the last update) or ``constant``.
        clip_epsilon: PPO ratio clip. ``clip_value``: clip the value loss with the same epsilon.
        critic_coeff: value-loss multiplier. ``loss_critic_type``: ``l2`` | ``l1`` | ``smooth_l1``.
        entropy_coeff: entropy bonus multiplier.
        max_grad_norm: global gradient-norm clip.
        gamma, lmbda: discount and GAE lambda.
        normalize_advantage: standardise advantages over the whole batch (as HEIGHT does).
        value_estimate: ``collected`` (values from the collection pass, the critic re-run only where a
            bootstrap value is missing) or ``recompute`` (``GAE.for_recurrent`` re-runs the recurrent
            critic over the batch); both give the same advantages, ``collected`` at a fraction of
            the cost. See :meth:`prism_rl.train.ppo.PolicyTrainer.compute_advantage`.
        time_limit: ``bootstrap`` (a timeout is a cut, not an end: its last step is bootstrapped
            with ``V(s_{t+1})``, partial-episode bootstrapping) or ``terminal`` (a timeout ends the
            task with no future return, as HEIGHT trains; pair it with ``policy.time_input=true``
            so the state says how much time is left). Pardo et al., "Time Limits in
            Reinforcement Learning" (ICML 2018).
        reward_scaling: divide rewards by a running standard deviation of the discounted return
            before the value targets are computed (:class:`prism_rl.train.ppo.ReturnScaler`;
            Engstrom et al., "Implementation Matters in Deep Policy Gradients", ICLR 2020), so
            the critic regresses targets of order 1 instead of +-20.
    """

    num_envs: int = 32
    rollout_steps: int = 64
    epochs: int = 2
    minibatches: int = 8
    lr: float = 3e-4
    lr_schedule: str = "linear"
    lr_final_fraction: float = 0.1
    adam_eps: float = 1e-5
    clip_epsilon: float = 0.2
    clip_value: bool = True
    critic_coeff: float = 0.25
    loss_critic_type: str = "l2"
    entropy_coeff: float = 0.01
    max_grad_norm: float = 0.5
    gamma: float = 0.99
    lmbda: float = 0.95
    normalize_advantage: bool = True
    value_estimate: str = "collected"
    time_limit: str = "bootstrap"
    reward_scaling: bool = False

    def __post_init__(self) -> None:
        normalize(self, "ppo.")
        self.validate()

    def validate(self, prefix: str = "ppo.") -> None:
        c = Checker(self, prefix).types(write=False)
        for name in ("num_envs", "rollout_steps", "epochs", "minibatches"):
            c.at_least(name, 1)
        c.positive("lr", "adam_eps", "clip_epsilon", "critic_coeff", "max_grad_norm")
        c.nonnegative("entropy_coeff")
        c.in_range("lr_final_fraction", 0.0, 1.0)
        c.in_range("gamma", 0.0, 1.0, lo_open=True)
        c.in_range("lmbda", 0.0, 1.0)
        c.one_of("lr_schedule", LR_SCHEDULES)
        c.one_of("loss_critic_type", LOSS_CRITIC_TYPES)
        c.one_of("value_estimate", VALUE_ESTIMATES)
        c.one_of("time_limit", TIME_LIMITS)
        c.done()
        c.require(self.num_envs % self.minibatches == 0, "minibatches",
                  f"must divide {prefix}num_envs={self.num_envs} (minibatches are whole env sequences)")
        c.done()

    @property
    def frames_per_batch(self) -> int:
        return self.num_envs * self.rollout_steps


@dataclass
class PeriodicEvalConfig:
    """``eval``: periodic evaluation during training on held-out seeds (deterministic actions, one episode per eval env).

    Attributes:
        every: evaluate every this many updates (0: never; the final evaluation runs if > 0).
        episodes: episodes per evaluation (= eval envs, each runs exactly its first episode, so short
            and long episodes are counted alike).
        seed: scenario seed of the eval envs, disjoint from the training ``seed``; the same episodes
            are replayed at every evaluation.
        max_steps: safety cap on steps per evaluation (the env's own time limit ends episodes first).
        video_every: every this many held-out evaluations (the ``video_every``-th, ``2 * video_every``-th,
            ...), record the first evaluation episode (env 0's, deterministic actions) into the run's
            logger as ``video/eval`` (TensorBoard: an animated image; CSV: ``videos/``); 0 (default):
            never. Needs an env with ``render(env_index, width, height)`` (``CrowdNavEnv``).
        video_size: width and height of the video's frames (pixels, the PyBullet top-down camera).
    """

    every: int = 25
    episodes: int = 32
    seed: int = 1_000_003
    max_steps: int = 600
    video_every: int = 0
    video_size: int = 128

    def __post_init__(self) -> None:
        normalize(self, "eval.")
        self.validate()

    def validate(self, prefix: str = "eval.") -> None:
        c = Checker(self, prefix).types(write=False)
        c.nonnegative("every", "seed", "video_every")
        c.at_least("episodes", 1)
        c.at_least("max_steps", 1)
        c.at_least("video_size", 16)
        c.done()


@dataclass
class CurriculumConfig:
    """``curriculum``: an easier task at the start of training that becomes the env's own.

    The robot's goal distance range and the share of humans that react to it start at the values
    given here and move linearly to the env's (``env.*``, e.g. the ``paper`` regime's 7-9 m and 0.2)
    over the first ``frames`` training frames; from then on the training env is the env asked for.
    Each env's next drawn episode reads the current values
    (:meth:`prism_rl.envs.CrowdNavEnv.set_scenario_fields`); the held-out evaluations always play
    the env asked for. Needs ``collector=sync`` (the training envs in the trainer's process).

    Attributes:
        frames: training frames over which the values reach the env's (0: no curriculum).
        goal_distance: ``[lo, hi]`` metres at frame 0 (null: the env's from the start).
        robot_visible_fraction: the share of humans that react to the robot at frame 0 (null: the env's).
    """

    frames: int = 0
    goal_distance: tuple[float, float] | None = None
    robot_visible_fraction: float | None = None

    def __post_init__(self) -> None:
        normalize(self, "curriculum.")
        self.validate()

    def validate(self, prefix: str = "curriculum.") -> None:
        c = Checker(self, prefix).types(write=False)
        c.nonnegative("frames")
        if self.goal_distance is not None:
            c.ordered("goal_distance", lo=0.0, lo_open=True)
        if self.robot_visible_fraction is not None:
            c.in_range("robot_visible_fraction", 0.0, 1.0)
        c.done()

    @property
    def enabled(self) -> bool:
        return self.frames > 0 and (self.goal_distance is not None or self.robot_visible_fraction is not None)

    def values(self, frames: int, sim) -> dict[str, Any]:
        """The scenario fields after ``frames`` training frames, for the env config ``sim``
        (:class:`~prism_rl.sim.SimConfig`): each given start value moved linearly toward ``sim``'s
        (``{}`` without a curriculum)."""
        if not self.enabled:
            return {}
        t = min(1.0, max(0.0, frames / self.frames))
        out: dict[str, Any] = {}
        if self.goal_distance is not None:
            out["goal_distance"] = tuple(a + t * (b - a) for a, b in zip(self.goal_distance, sim.goal_distance))
        if self.robot_visible_fraction is not None:
            a, b = self.robot_visible_fraction, sim.robot_visible_fraction
            out["robot_visible_fraction"] = a + t * (b - a)
        return out


#: the name this class had (``TrainConfig.eval``); phase 1's is :class:`prism_rl.train.encoder_config.EncoderEvalConfig`
EvalConfig = PeriodicEvalConfig


_RAY_HOST_PORT = re.compile(r"(?P<host>[A-Za-z0-9](?:[A-Za-z0-9.\-]*[A-Za-z0-9])?|\[[0-9A-Fa-f:.]+\]):(?P<port>\d{1,5})")


def parse_ray_address(address: str) -> tuple[str, int] | None:
    """``(host, port)`` of a ``<host>:<port>`` or ``ray://<host>:<port>`` address (None for ``auto``);
    ``ValueError`` naming what is wrong otherwise.

    Examples:
        >>> parse_ray_address("ray://10.0.0.2:10001"), parse_ray_address("auto")
        (('10.0.0.2', 10001), None)
    """
    if address == "auto":
        return None
    rest = address[len("ray://"):] if address.startswith("ray://") else address
    match = _RAY_HOST_PORT.fullmatch(rest)
    if match is None:
        raise ValueError("not <host>:<port>")
    port = int(match["port"])
    if not 1 <= port <= 65535:
        raise ValueError(f"port {port} outside 1-65535")
    return match["host"].strip("[]"), port


def ray_address_problem(address) -> str | None:
    """What is wrong with a ``ray_address`` value, or None."""
    if not isinstance(address, str) or not address:
        return "an empty address"
    try:
        parse_ray_address(address)
    except ValueError as err:
        return str(err)
    return None


@dataclass
class EncoderRef:
    """The frozen PRISM encoder (``policy=prism`` only).

    Attributes:
        checkpoint: path of a phase-1 encoder checkpoint.
        untrained: allow a randomly initialised encoder when ``checkpoint`` is null (smoke tests only).
        config: :class:`prism_rl.models.PrismEncoderConfig` fields for the untrained encoder.
    """

    checkpoint: str | None = None
    untrained: bool = False
    config: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        normalize(self, "encoder.")
        self.validate()

    def validate(self, prefix: str = "encoder.") -> None:
        from prism_rl.models import PrismEncoderConfig

        c = Checker(self, prefix).types(write=False)
        try:
            from_mapping(PrismEncoderConfig, self.config, f"{prefix}config")
        except (ValueError, TypeError) as err:
            c.fail("config", f"is not a valid PrismEncoderConfig: {err}")
        c.done()


@dataclass
class TrainConfig:
    """Everything ``prism-train`` reads (``conf/train.yaml`` plus the ``env``/``policy``/``ppo`` groups).

    Attributes:
        seed: seeds torch, numpy, python and the training envs' scenario streams.
        device: ``cpu`` or ``cuda[:i]`` for the network and the env's output tensors.
        total_frames: env steps (summed over envs) to train for.
        run_name: run directory name (Hydra: ``outputs/policy/<run_name>``).
        resume: ``false``: a fresh run (an existing ``<run_dir>/checkpoints/last.pt`` is refused);
            ``true``: continue from it (a missing one is refused); ``auto``: continue when it
            exists, else start fresh.
        checkpoint_every: updates between checkpoints (always one at the end).
        log_every: updates between logged scalars.
        episode_window: recent finished episodes over which rates are computed.
        progress: show a tqdm progress bar.
        logger: ``tensorboard`` (default, ``tb/``), ``csv`` (``csv/``) or ``none``, through TorchRL's
            ``get_logger`` (:mod:`prism_rl.loggers`); ``metrics.jsonl`` and ``eval.jsonl`` are written
            whatever the logger.
        torch_threads: ``torch.set_num_threads`` for this process (0: leave torch's default). 1 is
            fastest on a small shared CPU: the simulator runs in the same process between network
            calls, and two OpenMP threads spin-wait on each other whenever a core is taken.
        learner_threads: ``torch.set_num_threads`` during the optimisation phase only (0: the same as
            ``torch_threads``). With ``collector=sync`` nothing else runs then, so the update can use
            every core the run owns (2 on an otherwise idle 2-core machine) while collection keeps
            ``torch_threads``; leave 0 when several runs or collector workers share the cores.
        collector: ``sync`` (collect, then optimise; deterministic given ``seed``), ``async``
            (worker processes collect the next batches while this one optimises: about twice the
            frames/s when two cores are free; a batch is collected by a policy up to
            ``collector_workers`` updates behind, which PPO's stored behaviour log-probs account
            for), ``multi`` (worker processes share the envs and collect each batch together, then
            wait for the update: on-policy) or ``ray`` (as ``multi``, on Ray actors: a cluster).
            Only ``sync`` is bitwise deterministic. See :mod:`prism_rl.train.collectors`.
        collector_workers: worker processes (``async``: each simulates ``ppo.num_envs`` envs;
            ``multi`` / ``ray``: they share them, so it must divide ``ppo.num_envs``); 1 for ``sync``.
        collector_oversubscribe: allow more busy local processes than CPU cores (refused otherwise,
            before anything is built).
        ray_address: ``collector=ray``: ``null`` starts a local Ray instance (127.0.0.1, with
            ``collector_workers x ray_worker_cpus`` CPUs); ``auto`` joins the Ray cluster this node
            belongs to (``RAY_ADDRESS`` or ``ray start`` here); ``<host>:<port>`` a cluster's head (GCS
            port); ``ray://<host>:<port>`` one through Ray Client. Anything else is refused, and so is
            an address where nothing answers within ``ray_connect_timeout`` (before anything is built).
        ray_worker_cpus: CPUs Ray reserves for each worker actor (a local instance gets them all; more
            than this machine's cores is refused unless ``collector_oversubscribe=true``).
        ray_connect_timeout: seconds the pre-flight waits for the Ray head to answer.
        env: the env group: ``setting`` plus :class:`prism_rl.sim.SimConfig` overrides (validated
            as a ``SimConfig``).
        policy: the network (:class:`~prism_rl.models.height.HeightConfig`). Its input sizes come from
            the env and the encoder, not from a second setting: :func:`resolve` takes
            ``policy.lidar_rays`` from ``env.lidar_rays`` (a different value given explicitly is
            refused) and ``policy.style_dim`` from the encoder; this config keeps what was given.
        prism: keyword arguments of :func:`prism_rl.transforms.prism_transforms`. The training and
            evaluation envs default to ``history_output="when_encoding"`` (the policy reads ``z`` and
            ``alpha`` only; they are the same either way).
        curriculum: :class:`CurriculumConfig` (off by default).
    """

    seed: int = 0
    device: str = "cpu"
    total_frames: int = 2_000_000
    run_name: str = "run"
    resume: bool | str = False
    checkpoint_every: int = 20
    log_every: int = 1
    episode_window: int = 200
    progress: bool = True
    logger: str = "tensorboard"
    torch_threads: int = 1
    learner_threads: int = 0
    collector: str = "sync"
    collector_workers: int = 1
    collector_oversubscribe: bool = False
    ray_address: str | None = None
    ray_worker_cpus: int = 1
    ray_connect_timeout: float = 10.0
    env: dict = field(default_factory=lambda: {"setting": "train"})
    policy: HeightConfig = field(default_factory=HeightConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    eval: PeriodicEvalConfig = field(default_factory=PeriodicEvalConfig)
    encoder: EncoderRef = field(default_factory=EncoderRef)
    prism: dict = field(default_factory=dict)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "TrainConfig":
        """Build and validate a (Hydra) mapping as a whole; every error names the field and the allowed
        values. The values are converted to their annotations here (``2e8`` frames become an int)."""
        values = {k: v for k, v in dict(values).items() if k != "hydra"}
        nested = {"policy": HeightConfig, "ppo": PPOConfig, "eval": PeriodicEvalConfig, "encoder": EncoderRef,
                  "curriculum": CurriculumConfig}
        problems = []
        for name, klass in nested.items():
            if name not in values:
                continue
            if not isinstance(values[name], Mapping):
                problems.append(f"{name}={values[name]!r} must be a mapping of {klass.__name__} fields")
                continue
            try:
                values[name] = from_mapping(klass, values[name], name)
            except UnknownFieldError:
                raise
            except ConfigError as err:
                problems.extend(err.problems)
        if problems:
            raise ConfigError(problems)
        cfg = normalize(from_mapping(cls, values, "train"), skip=tuple(nested))
        cfg.validate()
        return cfg

    def validate(self) -> None:
        """Every field, the nested configs, the env (as a :class:`~prism_rl.sim.SimConfig`), the PRISM
        transform options and the rules between them; one :class:`~prism_rl.validation.ConfigError`
        lists every problem. Nothing is changed: what follows from the config is :func:`resolve`'s.
        What depends on the machine that runs the job (CUDA) is checked there, by the trainer."""
        self._check()

    def _check(self):
        """:meth:`validate`; returns the env's :class:`~prism_rl.sim.SimConfig`."""
        from prism_rl.sim import env_config

        c = Checker(self).types(skip=("policy", "ppo", "eval", "encoder", "curriculum"), write=False)
        for name in ("policy", "ppo", "eval", "encoder", "curriculum"):
            c.nested(name)
        c.nonnegative("seed", "torch_threads", "learner_threads")
        for name in ("total_frames", "checkpoint_every", "log_every", "episode_window"):
            c.at_least(name, 1)
        c.require(isinstance(self.resume, bool) or self.resume == "auto", "resume", "unknown; allowed: false, true, auto")
        c.one_of("collector", COLLECTORS)
        c.at_least("collector_workers", 1)
        c.at_least("ray_worker_cpus", 1)
        c.require(self.ray_address is None or ray_address_problem(self.ray_address) is None, "ray_address",
                  "unknown; allowed: null (a local Ray instance), auto, <host>:<port>, ray://<host>:<port>"
                  + (f" ({ray_address_problem(self.ray_address)})" if self.ray_address is not None
                     and ray_address_problem(self.ray_address) else ""))
        c.require(isinstance(self.ray_connect_timeout, (int, float)) and self.ray_connect_timeout > 0,
                  "ray_connect_timeout", "must be a number of seconds > 0")
        c.one_of("logger", LOGGERS)
        c.name("run_name")
        c.require(self.device == "cpu" or re.fullmatch(r"cuda(:\d+)?", self.device) is not None, "device",
                  "unknown; allowed: cpu, cuda, cuda:<index>")
        sim = None
        if c.require("setting" in self.env, "env", "must be a mapping with a 'setting' entry"):
            try:
                sim = env_config(self.env, "env.")
            except UnknownFieldError:
                raise
            except ConfigError as err:
                c.add(err)
        c.done()
        # ---- rules between fields (every field is well typed and in range here)
        if self.collector == "sync" and self.collector_workers != 1:
            c.fail("collector_workers", "needs collector=async, multi or ray (collector=sync runs in this process)")
        if self.collector in ("multi", "ray") and self.ppo.num_envs % self.collector_workers:
            c.fail("ppo.num_envs", f"must be divisible by collector_workers={self.collector_workers} "
                   f"(collector={self.collector} splits the envs over the workers)", self.ppo.num_envs)
        if self.curriculum.enabled and self.collector != "sync":
            c.fail("curriculum.frames", f"needs collector=sync (collector={self.collector} keeps the training envs in "
                   "worker processes)", self.curriculum.frames)
        if self.curriculum.enabled and sim is not None:
            try:
                dataclasses.replace(sim, **self.curriculum.values(0, sim))  # SimConfig validates itself
            except ConfigError as err:  # the starting task must be a valid env too
                c.add(ConfigError([f"curriculum.{p} (the curriculum's start)" for p in err.problems]))
        if self.eval.seed == self.seed:
            c.fail("eval.seed", f"must differ from seed={self.seed} (evaluation runs on held-out scenario seeds)",
                   self.eval.seed)
        if self.policy.variant == "prism" and self.encoder.checkpoint is None and not self.encoder.untrained:
            c.fail("encoder.checkpoint", "but policy=prism needs encoder.checkpoint=<path of a phase-1 encoder> "
                   "(or encoder.untrained=true for a smoke test with a random encoder)", None)
        if self.policy.variant == "prism" and self.encoder.checkpoint is not None and not Path(
                self.encoder.checkpoint).is_file():
            c.missing_file("encoder.checkpoint", self.encoder.checkpoint)
        elif (self.policy.variant == "prism" and self.encoder.checkpoint is not None
              and self.policy.input_scaling == "standard"):
            from prism_rl.train.checkpoint import CheckpointError
            from prism_rl.train.style_stats import checkpoint_style_statistics

            try:
                checkpoint_style_statistics(self.encoder.checkpoint)
            except (ValueError, CheckpointError) as err:
                c.fail("policy.input_scaling", f"standardises z, but {err}", self.policy.input_scaling)
        if self.policy.action_head != sim.action_space:
            c.fail("policy.action_head", f"needs env.action_space={self.policy.action_head!r} "
                   f"(env.action_space={sim.action_space!r} needs policy.action_head={sim.action_space!r})",
                   self.policy.action_head)
        # the policy's LiDAR input is the env's LiDAR: one setting (env.lidar_rays), not two
        default_rays = HeightConfig.__dataclass_fields__["lidar_rays"].default
        if self.policy.lidar_rays not in (default_rays, sim.lidar_rays):
            c.fail("policy.lidar_rays", f"differs from env.lidar_rays={sim.lidar_rays}: the policy's LiDAR size is "
                   "taken from the env; set env.lidar_rays only", self.policy.lidar_rays)
        need = min_lidar_rays(self.policy.lidar_kernels, self.policy.lidar_strides)
        if sim.lidar_rays < need:
            c.fail("env.lidar_rays", f"is too few rays for the policy's LiDAR Conv1d stack (policy.lidar_kernels="
                   f"{list(self.policy.lidar_kernels)}, policy.lidar_strides={list(self.policy.lidar_strides)}): "
                   f"needs >= {need}", sim.lidar_rays)
        if self.policy.variant == "prism":
            self._check_prism_options(c)
        c.done()
        return sim

    def _check_prism_options(self, c: Checker) -> None:
        """``prism``: known keyword arguments of ``prism_transforms`` with values its transforms accept
        (built around a stand-in encoder: the options are checked, nothing is loaded)."""
        from prism_rl.transforms import prism_transforms

        known = [n for n in inspect.signature(prism_transforms).parameters if n != "encoder"]
        unknown = sorted(set(self.prism) - set(known))
        if unknown:
            c.fail("prism", f"has unknown option(s) {unknown}; known: {', '.join(known)}")
            return

        class _Stand(torch.nn.Module):
            T = int(self.prism.get("T") or self.encoder.config.get("T", 30))
            out_dim = 1

        try:
            prism_transforms(_Stand(), **self.prism)
        except (ValueError, TypeError) as err:
            c.fail("prism", f"is refused by the PRISM transforms: {err}")

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["policy"] = self.policy.to_dict()
        return out


@dataclass(frozen=True)
class ResolvedTrainConfig:
    """What a validated :class:`TrainConfig` implies, computed once (:func:`resolve`) and read by the
    trainer; the user's config (``config``) is left as it was given.

    Attributes:
        config: the validated config.
        sim: the env mapping as a :class:`~prism_rl.sim.SimConfig` (setting, regime and overrides applied).
        policy: the network's config with its input sizes filled in: ``lidar_rays`` (the env's
            LiDAR) and ``style_dim`` (the encoder's output size, ``policy=prism``).
    """

    config: TrainConfig
    sim: Any
    policy: HeightConfig

    @property
    def lidar_rays(self) -> int:
        return self.policy.lidar_rays

    @property
    def style_dim(self) -> int:
        return self.policy.style_dim

    def to_dict(self) -> dict[str, Any]:
        """The config as a run records it (``config.json``, the checkpoint's ``config``): the user's
        values with the network's derived sizes."""
        out = self.config.to_dict()
        out["policy"] = self.policy.to_dict()
        return out


def resolve(cfg: TrainConfig, *, lidar_rays: int | None = None, style_dim: int | None = None) -> ResolvedTrainConfig:
    """What follows from a validated ``cfg`` (:class:`ResolvedTrainConfig`), computed without changing it
    and without validating it again (:meth:`TrainConfig.from_dict` did, once).

    Args:
        cfg: the validated config.
        lidar_rays: the LiDAR size of the env actually built (default: ``env.lidar_rays``).
        style_dim: the style size ``D`` of the encoder actually loaded (default: ``policy.style_dim``).
    """
    import dataclasses

    from prism_rl.sim import env_config

    sim = env_config(cfg.env, "env.")
    policy = dataclasses.replace(cfg.policy, lidar_rays=int(sim.lidar_rays if lidar_rays is None else lidar_rays),
                                 style_dim=int(cfg.policy.style_dim if style_dim is None else style_dim))
    return ResolvedTrainConfig(cfg, sim, policy)


def register_schemas() -> None:
    """Store the schemas of ``conf/train.yaml`` in Hydra's ``ConfigStore`` (group ``schema``): ``train``
    (:class:`TrainConfig`), ``ppo`` (:class:`PPOConfig`, named by ``conf/ppo/*.yaml``) and ``policy``
    (:class:`~prism_rl.models.height.HeightConfig`, named by ``conf/policy/height.yaml``). Done when this
    module is imported (Hydra installed)."""
    register_schema("train", TrainConfig, group="schema")
    register_schema("ppo", PPOConfig, group="schema")
    register_schema("policy", HeightConfig, group="schema")


try:
    register_schemas()
except ImportError:  # no Hydra (the core install): nothing composes conf/ then
    pass


def compose_config(overrides: list[str] | tuple[str, ...] = ()) -> TrainConfig:
    """``conf/train.yaml`` (the packaged configs, :func:`prism_rl.config_dir`) with Hydra ``overrides``
    (``["policy=prism", "ppo.lr=1e-4"]``), validated."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    register_resolvers()
    with initialize_config_dir(config_dir=str(config_dir()), version_base=None):
        values = OmegaConf.to_container(compose(config_name="train", overrides=list(overrides)), resolve=True)
    return TrainConfig.from_dict(values)
