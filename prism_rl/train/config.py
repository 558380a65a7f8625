"""``prism-train``'s configs: what ``conf/train.yaml`` and its ``env`` / ``policy`` / ``ppo`` groups mean.

:class:`TrainConfig` (with :class:`PPOConfig`, :class:`EvalConfig`, :class:`EncoderRef`) validates a
resolved Hydra mapping before any work is done; every error names the field, the value and the
allowed values. :func:`compose_config` composes ``conf/train.yaml`` with overrides outside Hydra's
entry point (benchmarks, tests).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import torch

from prism_rl import CONF_DIR
from prism_rl.models.height import HeightConfig

__all__ = ["PPOConfig", "EvalConfig", "EncoderRef", "TrainConfig", "compose_config", "LR_SCHEDULES",
           "LOSS_CRITIC_TYPES", "LOGGERS", "VALUE_ESTIMATES", "COLLECTORS"]

LR_SCHEDULES = ("linear", "constant")
LOSS_CRITIC_TYPES = ("l2", "l1", "smooth_l1")
LOGGERS = ("tensorboard", "none")
VALUE_ESTIMATES = ("collected", "recompute")
COLLECTORS = ("sync", "async")


def _check(cond: bool, message: str) -> None:
    if not cond:
        raise ValueError(message)


def _from_mapping(cls, values: Mapping[str, Any] | None, prefix: str):
    values = dict(values or {})
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    _check(not unknown, f"{prefix}: unknown field(s) {unknown}; known fields: {sorted(known)}")
    return cls(**values)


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
    """

    num_envs: int = 32
    rollout_steps: int = 64
    epochs: int = 4
    minibatches: int = 4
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

    def __post_init__(self) -> None:
        for name in ("num_envs", "rollout_steps", "epochs", "minibatches"):
            v = getattr(self, name)
            _check(isinstance(v, int) and not isinstance(v, bool) and v >= 1,
                   f"ppo.{name}={v!r} must be an integer >= 1")
        _check(self.num_envs % self.minibatches == 0,
               f"ppo.minibatches={self.minibatches} must divide ppo.num_envs={self.num_envs} "
               "(minibatches are whole env sequences)")
        _check(self.lr > 0, f"ppo.lr={self.lr!r} must be > 0")
        _check(self.adam_eps > 0, f"ppo.adam_eps={self.adam_eps!r} must be > 0")
        _check(self.lr_schedule in LR_SCHEDULES,
               f"ppo.lr_schedule={self.lr_schedule!r} unknown; allowed: {', '.join(LR_SCHEDULES)}")
        _check(0.0 <= self.lr_final_fraction <= 1.0,
               f"ppo.lr_final_fraction={self.lr_final_fraction!r} must be in [0, 1]")
        _check(self.clip_epsilon > 0, f"ppo.clip_epsilon={self.clip_epsilon!r} must be > 0")
        _check(self.critic_coeff > 0, f"ppo.critic_coeff={self.critic_coeff!r} must be > 0")
        _check(self.loss_critic_type in LOSS_CRITIC_TYPES,
               f"ppo.loss_critic_type={self.loss_critic_type!r} unknown; allowed: {', '.join(LOSS_CRITIC_TYPES)}")
        _check(self.entropy_coeff >= 0, f"ppo.entropy_coeff={self.entropy_coeff!r} must be >= 0")
        _check(self.max_grad_norm > 0, f"ppo.max_grad_norm={self.max_grad_norm!r} must be > 0")
        _check(0.0 < self.gamma <= 1.0, f"ppo.gamma={self.gamma!r} must be in (0, 1]")
        _check(0.0 <= self.lmbda <= 1.0, f"ppo.lmbda={self.lmbda!r} must be in [0, 1]")
        _check(self.value_estimate in VALUE_ESTIMATES,
               f"ppo.value_estimate={self.value_estimate!r} unknown; allowed: {', '.join(VALUE_ESTIMATES)}")

    @property
    def frames_per_batch(self) -> int:
        return self.num_envs * self.rollout_steps


@dataclass
class EvalConfig:
    """Periodic evaluation on held-out seeds (deterministic actions, one episode per eval env).

    Attributes:
        every: evaluate every this many updates (0: never; the final evaluation runs if > 0).
        episodes: episodes per evaluation (= eval envs, each runs exactly its first episode, so short
            and long episodes are counted alike).
        seed: scenario seed of the eval envs, disjoint from the training ``seed``; the same episodes
            are replayed at every evaluation.
        max_steps: safety cap on steps per evaluation (the env's own time limit ends episodes first).
    """

    every: int = 25
    episodes: int = 32
    seed: int = 1_000_003
    max_steps: int = 600

    def __post_init__(self) -> None:
        _check(isinstance(self.every, int) and self.every >= 0, f"eval.every={self.every!r} must be an int >= 0")
        _check(isinstance(self.episodes, int) and self.episodes >= 1,
               f"eval.episodes={self.episodes!r} must be an int >= 1")
        _check(isinstance(self.max_steps, int) and self.max_steps >= 1,
               f"eval.max_steps={self.max_steps!r} must be an int >= 1")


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


@dataclass
class TrainConfig:
    """Everything ``prism-train`` reads (``conf/train.yaml`` plus the ``env``/``policy``/``ppo`` groups).

    Attributes:
        seed: seeds torch, numpy, python and the training envs' scenario streams.
        device: ``cpu`` or ``cuda[:i]`` for the network and the env's output tensors.
        total_frames: env steps (summed over envs) to train for.
        run_name: run directory name (Hydra: ``outputs/policy/<run_name>``).
        resume: continue from ``<run_dir>/checkpoints/last.pt``.
        checkpoint_every: updates between checkpoints (always one at the end).
        log_every: updates between logged scalars.
        episode_window: recent finished episodes over which rates are computed.
        progress: show a tqdm progress bar.
        logger: ``tensorboard`` or ``none``.
        torch_threads: ``torch.set_num_threads`` for this process (0: leave torch's default). 1 is
            fastest on a small shared CPU: the simulator runs in the same process between network
            calls, and two OpenMP threads spin-wait on each other whenever a core is taken.
        collector: ``sync`` (collect, then optimise; deterministic given ``seed``) or ``async`` (a
            worker process collects the next batch while this one optimises: about twice the
            frames/s when two cores are free; the batch is collected by a policy one update behind,
            which PPO's stored behaviour log-probs account for; not bitwise deterministic).
        env: the env group: ``setting`` plus :class:`prism_rl.sim.SimConfig` overrides.
        prism: keyword arguments of :func:`prism_rl.transforms.prism_transforms`. The training and
            evaluation envs default to ``history_output="when_encoding"`` (the policy reads ``z`` and
            ``alpha`` only; they are the same either way).
    """

    seed: int = 0
    device: str = "cpu"
    total_frames: int = 2_000_000
    run_name: str = "run"
    resume: bool = False
    checkpoint_every: int = 20
    log_every: int = 1
    episode_window: int = 200
    progress: bool = True
    logger: str = "tensorboard"
    torch_threads: int = 1
    collector: str = "sync"
    env: dict = field(default_factory=lambda: {"setting": "train"})
    policy: HeightConfig = field(default_factory=HeightConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    encoder: EncoderRef = field(default_factory=EncoderRef)
    prism: dict = field(default_factory=dict)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "TrainConfig":
        """Validate a (Hydra) mapping; every error names the field and the allowed values."""
        values = dict(values)
        nested = {
            "policy": lambda v: HeightConfig.from_dict(dict(v or {})),
            "ppo": lambda v: _from_mapping(PPOConfig, v, "ppo"),
            "eval": lambda v: _from_mapping(EvalConfig, v, "eval"),
            "encoder": lambda v: _from_mapping(EncoderRef, v, "encoder"),
        }
        for name, build in nested.items():
            if name in values:
                values[name] = build(values[name])
        if "total_frames" in values and isinstance(values["total_frames"], float):
            _check(values["total_frames"].is_integer(), f"total_frames={values['total_frames']!r} must be an integer")
            values["total_frames"] = int(values["total_frames"])
        cfg = _from_mapping(cls, {k: v for k, v in values.items() if k != "hydra"}, "train")
        cfg.validate()
        return cfg

    def validate(self) -> None:
        _check(isinstance(self.seed, int) and self.seed >= 0, f"seed={self.seed!r} must be an int >= 0")
        _check(isinstance(self.total_frames, int) and self.total_frames >= 1,
               f"total_frames={self.total_frames!r} must be an int >= 1")
        _check(isinstance(self.checkpoint_every, int) and self.checkpoint_every >= 1,
               f"checkpoint_every={self.checkpoint_every!r} must be an int >= 1")
        _check(isinstance(self.log_every, int) and self.log_every >= 1,
               f"log_every={self.log_every!r} must be an int >= 1")
        _check(isinstance(self.episode_window, int) and self.episode_window >= 1,
               f"episode_window={self.episode_window!r} must be an int >= 1")
        _check(isinstance(self.torch_threads, int) and self.torch_threads >= 0,
               f"torch_threads={self.torch_threads!r} must be an int >= 0 (0: torch's default)")
        _check(self.collector in COLLECTORS,
               f"collector={self.collector!r} unknown; allowed: {', '.join(COLLECTORS)}")
        _check(self.logger in LOGGERS, f"logger={self.logger!r} unknown; allowed: {', '.join(LOGGERS)}")
        _check(bool(self.run_name) and "/" not in str(self.run_name) and str(self.run_name) not in (".", ".."),
               f"run_name={self.run_name!r} must be a non-empty name without '/'")
        dev = str(self.device)
        _check(dev == "cpu" or dev.startswith("cuda"), f"device={dev!r} unknown; allowed: cpu, cuda, cuda:<index>")
        if dev.startswith("cuda"):
            _check(torch.cuda.is_available(), f"device={dev!r} but torch.cuda.is_available() is False")
        _check(isinstance(self.env, Mapping) and "setting" in self.env,
               f"env must be a mapping with a 'setting' entry, got {self.env!r}")
        _check(self.eval.seed != self.seed, f"eval.seed={self.eval.seed} must differ from seed={self.seed} "
               "(evaluation runs on held-out scenario seeds)")
        if self.policy.variant == "prism":
            _check(self.encoder.checkpoint is not None or self.encoder.untrained,
                   "policy=prism needs encoder.checkpoint=<path of a phase-1 encoder> "
                   "(or encoder.untrained=true for a smoke test with a random encoder)")
            if self.encoder.checkpoint is not None:
                _check(Path(self.encoder.checkpoint).is_file(),
                       f"encoder.checkpoint={self.encoder.checkpoint!r}: no such file")
        if self.policy.action_head == "continuous":
            _check(self.env.get("action_space", "discrete") == "continuous",
                   "policy.action_head=continuous needs env.action_space=continuous")
        else:
            _check(self.env.get("action_space", "discrete") == "discrete",
                   "env.action_space=continuous needs policy.action_head=continuous")

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["policy"] = self.policy.to_dict()
        return out


def compose_config(overrides: list[str] | tuple[str, ...] = ()) -> TrainConfig:
    """``conf/train.yaml`` with Hydra ``overrides`` (``["policy=prism", "ppo.lr=1e-4"]``), validated."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        values = OmegaConf.to_container(compose(config_name="train", overrides=list(overrides)), resolve=True)
    return TrainConfig.from_dict(values)
