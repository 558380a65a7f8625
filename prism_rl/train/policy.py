"""``prism-train``: PPO training of the HEIGHT / PRISM / oracle navigation policy (paper phase 2).

Reads top to bottom like a CleanRL script, but built from TorchRL parts::

    CrowdNavEnv [N]  (+ PRISM transforms for policy=prism)  + InitTracker + GRU primer + RewardSum
        -> Collector (frames_per_batch = N x rollout_steps, data [N, T], time last; the policy
           writes action, its log-prob and the value V(s_t) in one pass of the shared trunk)
        -> GAE with values correct for the recurrent critic (collected V(s_t); the critic runs one
           step on the next observation and GRU state only where a bootstrap value is missing;
           ``ppo.value_estimate=recompute`` uses GAE.for_recurrent instead, same numbers)
        -> epochs x minibatches of whole env rows [N / minibatches, T]
        -> ClipPPOLoss (recurrent mode; one trunk pass feeds both heads) -> Adam -> grad-norm
           clipping -> linear LR schedule
        -> TensorboardLogger, progress bar, atomic checkpoints, periodic evaluation

Entry point (Hydra, ``conf/train.yaml``, groups ``env``, ``policy``, ``ppo``)::

    prism-train policy=height ppo=default seed=0
    prism-train policy=prism encoder.checkpoint=outputs/encoder/full/encoder.pt
    prism-train policy=oracle ppo=height_paper total_frames=2e8
    prism-train run_name=my_run resume=true          # continue a killed run

Programmatic use: :func:`train` (a config mapping and a run directory), :class:`PolicyTrainer`.

Run directory ``<run_dir>``: ``config.json`` (resolved), ``checkpoints/last.pt`` (every
``checkpoint_every`` updates and at the end, written atomically) and ``checkpoints/final.pt``,
``metrics.jsonl`` (one line per update), ``eval.jsonl`` (periodic evaluation), ``tb/`` (TensorBoard).

Resume restores model, optimiser, scheduler, counters, RNG states and the recent-episode window; the
environments start fresh episodes from a seed derived from ``(seed, updates)`` (in-flight episodes
of the killed run are lost, their frames are not counted twice), and TensorBoard events written
after the checkpoint are purged so the curves continue in the same run.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import math
import os
import pickle
import random
import sys
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch

from prism_rl import CONF_DIR, keys
from prism_rl.hparams import flatten_hparams
from prism_rl.io import atomic_torch_save
from prism_rl.models.height import VARIANTS as VARIANTS_ALL
from prism_rl.models.height import HeightActorCritic, HeightConfig

__all__ = [
    "CONF_DIR",
    "PPOConfig",
    "EvalConfig",
    "EncoderRef",
    "TrainConfig",
    "CheckpointError",
    "PolicyTrainer",
    "train",
    "save_checkpoint",
    "load_checkpoint",
    "slim_payload",
    "load_policy",
    "evaluate_policy",
    "main",
]

CHECKPOINT_FORMAT = "prism-rl/policy-checkpoint"
CHECKPOINT_VERSION = 1
LR_SCHEDULES = ("linear", "constant")
LOSS_CRITIC_TYPES = ("l2", "l1", "smooth_l1")
LOGGERS = ("tensorboard", "none")
VALUE_ESTIMATES = ("collected", "recompute")
COLLECTORS = ("sync", "async")
EPISODE_RETURN_KEY = "episode_reward"


# ====================================================================================== configs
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
            the cost. See :meth:`PolicyTrainer.compute_advantage`.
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
        prism: keyword arguments of :func:`prism_rl.transforms.prism_transforms`.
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


# ================================================================================== checkpoints
class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read safely or does not fit this run."""


def save_checkpoint(path: str | os.PathLike, payload: Mapping[str, Any]) -> Path:
    """Write ``payload`` atomically (:func:`prism_rl.io.atomic_torch_save`); returns the path."""
    return atomic_torch_save(path, dict(payload))


#: the entries :func:`load_checkpoint` requires: what evaluation reads (the rest resumes training)
POLICY_ENTRIES = ("signature", "model", "config", "counters")


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a policy checkpoint with ``torch.load(weights_only=True)``; refuse anything else."""
    path = Path(path)
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, AttributeError, ValueError, TypeError) as err:
        raise CheckpointError(
            f"refusing to load {path}: not a plain-tensor checkpoint (torch.load weights_only=True failed: "
            f"{str(err).splitlines()[0] if str(err) else type(err).__name__})") from err
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"refusing to load {path}: not a prism-rl policy checkpoint "
                              f"(expected format {CHECKPOINT_FORMAT!r})")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"refusing to load {path}: checkpoint version {payload.get('version')!r}, "
                              f"this code reads version {CHECKPOINT_VERSION}")
    for name in POLICY_ENTRIES:
        if name not in payload:
            raise CheckpointError(f"refusing to load {path}: entry {name!r} missing")
    return payload


def slim_payload(payload: Mapping[str, Any]) -> dict[str, Any]:
    """A loaded checkpoint without its training-only state (optimiser, scheduler, RNGs, episode
    window): what evaluation reads, about a third of the size; :func:`load_checkpoint` accepts it."""
    return {k: payload[k] for k in ("format", "version", *POLICY_ENTRIES)}


def _check_signature(saved: Mapping[str, Any], current: Mapping[str, Any], path: Path) -> None:
    """Refuse a checkpoint written by another policy variant / encoder size / network config."""
    for name, what in (("variant", "policy variant"), ("style_dim", "encoder style size D"),
                       ("encoder", "encoder"), ("action_head", "action head")):
        if saved.get(name) != current.get(name):
            raise CheckpointError(
                f"refusing to load {path}: it was written with {what} {saved.get(name)!r}, this run uses "
                f"{current.get(name)!r}. Use the matching policy/encoder, or another run_name.")
    if saved.get("config") != current.get("config"):
        diff = sorted(k for k in set(saved["config"]) | set(current["config"])
                      if saved["config"].get(k) != current["config"].get(k))
        raise CheckpointError(f"refusing to load {path}: policy network config differs in {diff}")


def _encoder_signature(encoder: torch.nn.Module | None) -> dict[str, Any] | None:
    """Config and weight digest of the frozen encoder (``None`` without one)."""
    if encoder is None:
        return None
    digest = hashlib.sha256()
    for name, tensor in sorted(encoder.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    cfg = getattr(encoder, "config", None)
    cfg = asdict(cfg) if cfg is not None and hasattr(cfg, "__dataclass_fields__") else None
    return {"config": cfg, "sha256": digest.hexdigest()}


def load_policy(path: str | os.PathLike, map_location: str | torch.device = "cpu",
                action_spec=None) -> tuple[HeightActorCritic, dict[str, Any]]:
    """Rebuild the trained network from a checkpoint (for evaluation): ``(net, payload)``."""
    payload = load_checkpoint(path, map_location)
    net = HeightActorCritic(HeightConfig.from_dict(payload["signature"]["config"]), action_spec)
    net.load_state_dict(payload["model"])
    return net.to(map_location), payload


# ========================================================================================= env
def _default_env_factory(num_envs: int, seed: int, device: str, env_cfg: Mapping[str, Any]):
    from prism_rl.envs import CrowdNavEnv

    env_cfg = dict(env_cfg)
    setting = env_cfg.pop("setting")
    env_cfg.pop("name", None)
    return CrowdNavEnv(num_envs=num_envs, setting=setting, seed=seed, device=device, **env_cfg)


def _load_encoder(ref: EncoderRef, device: str) -> torch.nn.Module:
    """The frozen PRISM encoder: from a phase-1 checkpoint, or untrained (smoke tests)."""
    from prism_rl.models import PrismEncoder, PrismEncoderConfig

    if ref.checkpoint is None:
        encoder = PrismEncoder(PrismEncoderConfig(**dict(ref.config)))
    else:
        from prism_rl.train.encoder import load_encoder

        encoder = load_encoder(ref.checkpoint, map_location="cpu")
    encoder.eval()
    encoder.requires_grad_(False)
    return encoder.to(device)


def _style_dim(encoder: torch.nn.Module) -> int:
    """``D`` of the encoder's style vector."""
    return int(encoder.out_dim)


def build_env(cfg: TrainConfig, num_envs: int, seed: int, net: HeightActorCritic,
              encoder: torch.nn.Module | None, env_factory: Callable | None = None):
    """The training / evaluation env: base env [+ PRISM transforms] + InitTracker + primer + RewardSum."""
    from torchrl.envs import Compose, InitTracker, RewardSum, TransformedEnv

    factory = env_factory or _default_env_factory
    base = factory(num_envs, seed, cfg.device, cfg.env)
    transforms = []
    if cfg.policy.variant == "prism":
        from prism_rl.transforms import prism_transforms

        style = prism_transforms(encoder, **dict(cfg.prism))
        transforms += list(style.transforms) if isinstance(style, Compose) else (
            list(style) if isinstance(style, (list, tuple)) else [style])
    transforms += [InitTracker(), net.make_primer(), RewardSum(in_keys=[keys.REWARD], out_keys=[EPISODE_RETURN_KEY])]
    return TransformedEnv(base, Compose(*transforms))


def _worker_env(cfg_values: Mapping[str, Any], num_envs: int, seed: int, encoder: torch.nn.Module | None,
                env_factory: Callable | None):
    """The training env, built inside an async collector's worker process."""
    cfg = TrainConfig.from_dict(cfg_values)
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(seed)
    net = HeightActorCritic(cfg.policy)  # for its GRU primer only
    return build_env(cfg, num_envs, seed, net, encoder, env_factory)


# ================================================================================== episodes
class EpisodeWindow:
    """Statistics of the most recent finished episodes (``("episode", name)`` at ``done``)."""

    NAMES = ("return",) + keys.EPISODE_STATS

    def __init__(self, size: int):
        self.size = size
        self.values = {name: deque(maxlen=size) for name in self.NAMES}
        self.total = 0

    def add(self, data) -> int:
        """Append the episodes that ended in ``data`` ([N, T] or [N]); returns how many."""
        done = data.get(("next", keys.DONE)).reshape(-1)
        if not done.any():
            return 0
        rows = {"return": data.get(("next", EPISODE_RETURN_KEY)).reshape(-1)[done]}
        for name in keys.EPISODE_STATS:
            rows[name] = data.get(("next", keys.EPISODE, name)).reshape(-1)[done]
        for name, vals in rows.items():
            self.values[name].extend(vals.float().cpu().tolist())
        self.total += int(done.sum())
        return int(done.sum())

    def summary(self) -> dict[str, float]:
        """Rates and means over the window; nav time and path length over successful episodes only."""
        if not self.values["return"]:
            return {}
        out = {"return": float(np.mean(self.values["return"]))}
        collision = np.zeros(len(self.values["success"]))
        for name in keys.EPISODE_OUTCOMES:
            rate = np.asarray(self.values[name], dtype=np.float64)
            out[f"{name}_rate"] = float(rate.mean())
            if name.startswith("collision"):
                collision = collision + rate
        out["collision_rate"] = float(collision.mean())
        success = np.asarray(self.values["success"], dtype=bool)
        for name in keys.EPISODE_METRICS:
            vals = np.asarray(self.values[name], dtype=np.float64)
            if name in ("nav_time", "path_length"):
                vals = vals[success]
            if vals.size:
                out[name] = float(vals.mean())
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"values": {k: list(v) for k, v in self.values.items()}, "total": self.total}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        for k, v in state["values"].items():
            self.values[k] = deque(v, maxlen=self.size)
        self.total = int(state["total"])


@torch.no_grad()
def evaluate_policy(env, actor, episodes: int, max_steps: int, seed: int | None = None,
                    window: "EpisodeWindow | None" = None) -> dict[str, float]:
    """Run the first episode of every env of ``env`` (``episodes`` = its batch size) with deterministic
    actions and return success / collision / timeout rates and means (nav time, path length over
    successes). ``seed`` (if given) re-seeds the env first so every call replays the same episodes."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    if seed is not None:
        env.set_seed(seed)
    n = env.batch_size[0]
    if n != episodes:
        raise ValueError(f"evaluation env has {n} envs, expected {episodes}")
    window = EpisodeWindow(n) if window is None else window
    start = window.total
    finished = torch.zeros(n, dtype=torch.bool, device=env.device)
    td = env.reset()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(max_steps):
            td = actor(td)
            td, nxt = env.step_and_maybe_reset(td)
            done = td.get(("next", keys.DONE)).reshape(n)
            new = done & ~finished
            if new.any():
                window.add(td[new])
                finished |= new
            if finished.all():
                break
            td = nxt
    out = window.summary()
    out["episodes"] = float(window.total - start)
    return out


# =================================================================================== trainer
class PolicyTrainer:
    """Owns setup, the collect / optimise loop, logging, checkpoints and resume.

    Args:
        cfg: a validated :class:`TrainConfig`.
        run_dir: where checkpoints, logs and metrics go.
        env_factory: ``(num_envs, seed, device, env_cfg) -> EnvBase`` (default: :class:`CrowdNavEnv`);
            tests pass a small fake env with the same keys.
    """

    def __init__(self, cfg: TrainConfig, run_dir: str | os.PathLike, env_factory: Callable | None = None):
        cfg.validate()
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.ckpt_dir = self.run_dir / "checkpoints"
        self.env_factory = env_factory
        #: callables ``(trainer) -> None`` run after each minibatch backward (tests use it to kill a run).
        self.minibatch_hooks: list[Callable[["PolicyTrainer"], None]] = []
        self.frames = 0
        self.updates = 0
        self.window = EpisodeWindow(cfg.episode_window)
        self._closed = False
        self._setup()

    # ------------------------------------------------------------------ setup
    def _seed_everything(self, seed: int) -> None:
        random.seed(seed)
        np.random.seed(seed % 2**32)
        torch.manual_seed(seed)

    def _setup(self) -> None:
        from torchrl.objectives import ClipPPOLoss
        from torchrl.objectives.value import GAE

        cfg, ppo = self.cfg, self.cfg.ppo
        last = self.ckpt_dir / "last.pt"
        payload = None
        if last.exists():
            if not cfg.resume:
                raise FileExistsError(
                    f"{last} exists: pass resume=true to continue that run, or choose another run_name")
            payload = load_checkpoint(last, cfg.device)
        if cfg.torch_threads:
            torch.set_num_threads(cfg.torch_threads)
        self._seed_everything(cfg.seed)
        self.device = torch.device(cfg.device)

        self.encoder = _load_encoder(cfg.encoder, cfg.device) if cfg.policy.variant == "prism" else None
        if self.encoder is not None:
            cfg.policy.style_dim = _style_dim(self.encoder)
        # the network needs the action spec: build one env-less probe of the spec from a tiny env
        probe = (self.env_factory or _default_env_factory)(1, cfg.seed, cfg.device, cfg.env)
        action_spec = probe.action_spec_unbatched
        probe.close()
        self.net = HeightActorCritic(cfg.policy, action_spec).to(self.device)
        self.signature = {**self.net.signature(), "encoder": _encoder_signature(self.encoder)}

        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=ppo.lr, eps=ppo.adam_eps)
        self.total_updates = max(1, math.ceil(cfg.total_frames / ppo.frames_per_batch))
        end = ppo.lr_final_fraction if ppo.lr_schedule == "linear" else 1.0
        self.scheduler = torch.optim.lr_scheduler.LinearLR(
            self.optimizer, start_factor=1.0, end_factor=end, total_iters=max(1, self.total_updates - 1))

        if payload is not None:
            self._restore(payload, last)
        self.env_seed = cfg.seed if self.updates == 0 else int(
            np.random.SeedSequence([cfg.seed, self.updates]).generate_state(1)[0])
        # async: the training env lives in the collector's worker process
        self.env = None if cfg.collector == "async" else build_env(
            cfg, ppo.num_envs, self.env_seed, self.net, self.encoder, self.env_factory)
        self.eval_env = None
        if cfg.eval.every > 0:
            self.eval_env = build_env(cfg, cfg.eval.episodes, cfg.eval.seed, self.net, self.encoder,
                                      self.env_factory)

        # the loss's critic is the value head alone: it reads the trunk features the actor has just
        # written into the same minibatch, so the trunk (attention, LiDAR, GRU) runs once per
        # minibatch and both loss terms still train it
        self.loss = ClipPPOLoss(
            actor_network=self.net.actor, critic_network=self.net.value_head,
            clip_epsilon=ppo.clip_epsilon, entropy_coeff=ppo.entropy_coeff, critic_coeff=ppo.critic_coeff,
            loss_critic_type=ppo.loss_critic_type, clip_value=ppo.clip_value, normalize_advantage=False)
        if ppo.value_estimate == "recompute":
            self.gae = GAE.for_recurrent(gamma=ppo.gamma, lmbda=ppo.lmbda, value_network=self.net.critic,
                                         average_gae=False)
        else:
            self.gae = GAE(gamma=ppo.gamma, lmbda=ppo.lmbda, value_network=None, average_gae=False)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._write_config()
        self._setup_logger()

    def _restore(self, payload: Mapping[str, Any], path: Path) -> None:
        _check_signature(payload["signature"], self.signature, path)
        try:
            self.net.load_state_dict(payload["model"])
            self.optimizer.load_state_dict(payload["optimizer"])
            self.scheduler.load_state_dict(payload["scheduler"])
            counters = payload["counters"]
            self.frames, self.updates = int(counters["frames"]), int(counters["updates"])
            self.window.load_state_dict(payload["episode_window"])
            rng = payload["rng"]
            torch.set_rng_state(rng["torch"].cpu())
            np.random.set_state(("MT19937", rng["numpy"].cpu().numpy().astype(np.uint32), int(rng["numpy_pos"]),
                                 0, 0.0))
            random.setstate((rng["python_version"], tuple(rng["python"].tolist()), None))
            if self.device.type == "cuda" and rng.get("cuda"):
                torch.cuda.set_rng_state_all([t.cpu() for t in rng["cuda"]])
        except (KeyError, RuntimeError, ValueError, TypeError) as err:
            raise CheckpointError(f"refusing to load {path}: malformed entry ({err})") from err
        if self.frames >= self.cfg.total_frames:
            print(f"[prism-train] {path} already holds {self.frames} >= total_frames={self.cfg.total_frames}")

    def _payload(self) -> dict[str, Any]:
        np_state = np.random.get_state()
        py_state = random.getstate()
        return {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "signature": self.signature,
            "model": self.net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "counters": {"frames": self.frames, "updates": self.updates, "episodes": self.window.total},
            "episode_window": self.window.state_dict(),
            "rng": {
                "torch": torch.get_rng_state(),
                "numpy": torch.from_numpy(np_state[1].astype(np.int64)),
                "numpy_pos": int(np_state[2]),
                "python_version": int(py_state[0]),
                "python": torch.tensor(py_state[1], dtype=torch.int64),
                "cuda": ([t.cpu() for t in torch.cuda.get_rng_state_all()]
                         if self.device.type == "cuda" else []),
            },
            "config": self.cfg.to_dict(),
        }

    def save(self, final: bool = False) -> Path:
        """Atomic checkpoint to ``checkpoints/last.pt`` (and ``final.pt`` at the end)."""
        payload = self._payload()
        path = self.ckpt_dir / "last.pt"
        save_checkpoint(path, payload)
        if final:
            save_checkpoint(self.ckpt_dir / "final.pt", payload)
        return path

    def _write_config(self) -> None:
        text = json.dumps(self.cfg.to_dict(), indent=2, default=str)
        tmp = self.run_dir / ".config.json.tmp"
        tmp.write_text(text)
        os.replace(tmp, self.run_dir / "config.json")

    def _setup_logger(self) -> None:
        self.logger = None
        # metrics.jsonl / eval.jsonl: drop lines written after the checkpoint we resumed from
        for name in ("metrics.jsonl", "eval.jsonl"):
            path = self.run_dir / name
            if path.exists():
                kept = [line for line in path.read_text().splitlines()
                        if line.strip() and json.loads(line)["frames"] <= self.frames]
                tmp = path.with_name(f".{name}.tmp")
                tmp.write_text("".join(line + "\n" for line in kept))
                os.replace(tmp, path)
        if self.cfg.logger == "tensorboard":
            from torch.utils.tensorboard import SummaryWriter
            from torchrl.record.loggers import TensorboardLogger

            purge = self.frames if self.updates > 0 else None

            class _Logger(TensorboardLogger):
                """torchrl's TensorboardLogger whose writer purges events after the resume step."""

                def _create_experiment(self):
                    return SummaryWriter(log_dir=os.path.join(self.log_dir, self.exp_name), purge_step=purge)

            self.logger = _Logger(exp_name=self.cfg.run_name, log_dir=str(self.run_dir / "tb"))
            if self.updates == 0:
                self.logger.log_hparams(flatten_hparams(self.cfg.to_dict()))

    def _log(self, metrics: Mapping[str, float], prefix: str = "") -> None:
        if self.logger is not None:
            for name, value in metrics.items():
                if value is not None and math.isfinite(value):
                    self.logger.log_scalar(f"{prefix}{name}", float(value), step=self.frames)

    def _append(self, name: str, record: Mapping[str, Any]) -> None:
        with open(self.run_dir / name, "a") as f:
            f.write(json.dumps(record) + "\n")

    # ---------------------------------------------------------------- optimise
    @torch.no_grad()
    def compute_advantage(self, data) -> None:
        """Write ``state_value``, ``("next", "state_value")``, ``advantage`` and ``value_target`` into
        ``data`` ``[N, T]`` (time last).

        ``value_estimate=collected``: ``V(s_t)`` is the value head's output during collection (same
        parameters, same recurrent state as a recurrent re-run would use), ``V(s_{t+1})`` is
        ``V(s_{t+1})`` of the next row inside an episode, and the critic runs one step on the
        ``next`` observation and recurrent state only where that row does not exist: the last step
        of the rollout and truncated episode ends (terminated ends are not bootstrapped).
        ``value_estimate=recompute``: :meth:`torchrl.objectives.value.GAE.for_recurrent` re-runs the
        recurrent critic over both sequences (twice the cost, the reference path).
        """
        from torchrl.modules import set_recurrent_mode

        ppo = self.cfg.ppo
        if ppo.value_estimate == "recompute":
            data.exclude("state_value", ("next", "state_value"), inplace=True)
            with set_recurrent_mode(True):
                self.gae(data)
            # GAE writes its value estimate to a shallow copy when an input holds NaN (the NaN
            # stiffness of the robot slot does so for policy=oracle): recover V from
            # value_target = advantage + V, which it writes in place
            if "state_value" not in data.keys():
                data.set("state_value", data.get("value_target") - data.get("advantage"))
        else:
            value = data.get("state_value")  # [N, T, 1]
            next_value = torch.zeros_like(value)
            next_value[:, :-1] = value[:, 1:]
            done = data.get(("next", keys.DONE)).reshape(value.shape)
            terminated = data.get(("next", keys.TERMINATED)).reshape(value.shape)
            bootstrap = done & ~terminated
            bootstrap[:, -1] = ~terminated[:, -1]
            bootstrap = bootstrap.squeeze(-1)
            if bootstrap.any():
                nxt = data.get("next")[bootstrap].select(*self.net.critic.in_keys, strict=True)
                next_value[bootstrap] = self.net.critic(nxt).get("state_value")
            data.set(("next", "state_value"), next_value)
            self.gae(data)
        if ppo.normalize_advantage:
            adv = data.get("advantage")
            data.set("advantage", (adv - adv.mean()) / adv.std().clamp_min(1e-8))

    def _optimise(self, data) -> dict[str, float]:
        """Advantages, then ``epochs x minibatches`` PPO steps on whole env rows; returns mean loss terms."""
        from torchrl.modules import set_recurrent_mode

        ppo = self.cfg.ppo
        self.compute_advantage(data)
        # only what the loss reads (drops "next", the PRISM history, ...): cheaper minibatch indexing
        # (the stale trunk features are dropped too: the actor recomputes them for the value head)
        data = data.select(*self.net.actor.in_keys, keys.ACTION, "action_log_prob", "advantage", "value_target",
                           "state_value")
        n = data.shape[0]
        per = n // ppo.minibatches
        sums: dict[str, float] = {}
        count = 0
        params = list(self.net.parameters())
        for _ in range(ppo.epochs):
            perm = torch.randperm(n)
            for i in range(ppo.minibatches):
                batch = data[perm[i * per:(i + 1) * per].to(data.device)]
                with set_recurrent_mode(True):
                    out = self.loss(batch)
                total = out["loss_objective"] + out["loss_critic"] + out.get("loss_entropy", 0.0)
                self.optimizer.zero_grad(set_to_none=True)
                total.backward()
                for hook in self.minibatch_hooks:
                    hook(self)
                grad_norm = torch.nn.utils.clip_grad_norm_(params, ppo.max_grad_norm)
                self.optimizer.step()
                row = {k: float(v.detach()) for k, v in out.items() if v.numel() == 1}
                row["loss_total"] = float(total.detach())
                row["grad_norm"] = float(grad_norm)
                for k, v in row.items():
                    sums[k] = sums.get(k, 0.0) + v
                count += 1
        return {k: v / count for k, v in sums.items()}

    # -------------------------------------------------------------------- loop
    def train(self) -> dict[str, Any]:
        """Collect and optimise until ``total_frames``; returns the last metrics."""
        from torchrl.collectors import Collector
        from tqdm import tqdm

        cfg, ppo = self.cfg, self.cfg.ppo
        remaining = cfg.total_frames - self.frames
        last_metrics: dict[str, Any] = {"frames": self.frames, "updates": self.updates}
        if remaining <= 0:
            return last_metrics
        batches = math.ceil(remaining / ppo.frames_per_batch)
        common = dict(frames_per_batch=ppo.frames_per_batch, total_frames=batches * ppo.frames_per_batch,
                      device=self.device, auto_register_policy_transforms=False)
        if cfg.collector == "async":
            env_fn = functools.partial(_worker_env, cfg.to_dict(), ppo.num_envs, self.env_seed, self.encoder,
                                       self.env_factory)
            collector = Collector(env_fn, self.net.operator, num_collectors=1, sync=False,
                                  track_policy_version=True, **common)
        else:
            collector = Collector(self.env, self.net.operator, **common)
        bar = tqdm(total=cfg.total_frames, initial=self.frames, disable=not cfg.progress, unit="frames",
                   dynamic_ncols=True, file=sys.stdout)
        start_updates = self.updates
        try:
            t0 = time.perf_counter()
            for data in collector:
                t_collect = time.perf_counter() - t0
                self.net.train()
                self.window.add(data)
                metrics = self._optimise(data)
                if cfg.collector == "async":
                    collector.update_policy_weights_()
                self.scheduler_step()
                t_total = time.perf_counter() - t0
                frames = data.numel()
                self.frames += frames
                self.updates += 1
                metrics.update({"lr": self._lr_used, "fps": frames / t_total, "fps_collect": frames / max(t_collect, 1e-9),
                                "episodes": float(self.window.total)})
                if "policy_version" in data.keys():
                    # updates between the weights that collected the batch and the ones it trained
                    version = data.get("policy_version").float().mean().item()
                    metrics["policy_lag"] = (self.updates - 1 - start_updates) - version
                summary = self.window.summary()
                metrics.update({f"episode/{k}": v for k, v in summary.items()})
                if self.updates % cfg.log_every == 0:
                    self._log({f"train/{k}": v for k, v in metrics.items()})
                self._append("metrics.jsonl", {"frames": self.frames, "updates": self.updates, **metrics})
                bar.update(frames)
                bar.set_postfix(fps=f"{metrics['fps']:.0f}", success=f"{summary.get('success_rate', float('nan')):.2f}",
                                refresh=False)
                last_metrics = {"frames": self.frames, "updates": self.updates, **metrics}
                done = self.frames >= cfg.total_frames
                if cfg.eval.every and (self.updates % cfg.eval.every == 0 or done):
                    ev = self.evaluate()
                    last_metrics.update({f"eval/{k}": v for k, v in ev.items()})
                if self.updates % cfg.checkpoint_every == 0 and not done:
                    self.save()
                if done:
                    break
                t0 = time.perf_counter()
            self.save(final=True)
        finally:
            bar.close()
            collector.shutdown(close_env=cfg.collector == "async")
        return last_metrics

    def scheduler_step(self) -> None:
        """Advance the LR schedule after an update (remembering the rate that update used)."""
        self._lr_used = self.optimizer.param_groups[0]["lr"]
        if self.updates + 1 < self.total_updates:
            self.scheduler.step()

    def evaluate(self) -> dict[str, float]:
        """Deterministic episodes on the held-out eval seeds; logged under ``eval/``."""
        if self.eval_env is None:
            self.eval_env = build_env(self.cfg, self.cfg.eval.episodes, self.cfg.eval.seed, self.net,
                                      self.encoder, self.env_factory)
        self.net.eval()
        out = evaluate_policy(self.eval_env, self.net.actor, self.cfg.eval.episodes, self.cfg.eval.max_steps,
                              seed=self.cfg.eval.seed)
        self.net.train()
        self._log({f"eval/{k}": v for k, v in out.items()})
        self._append("eval.jsonl", {"frames": self.frames, "updates": self.updates, **out})
        return out

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for env in (self.env, self.eval_env):
            if env is not None and not env.is_closed:
                env.close()
        if self.logger is not None:
            self.logger.experiment.flush()
            self.logger.experiment.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def train(config: Mapping[str, Any] | TrainConfig, run_dir: str | os.PathLike,
          env_factory: Callable | None = None) -> dict[str, Any]:
    """Validate ``config``, train, close everything; returns the last metrics."""
    cfg = config if isinstance(config, TrainConfig) else TrainConfig.from_dict(config)
    with PolicyTrainer(copy.deepcopy(cfg), run_dir, env_factory) as trainer:
        return trainer.train()


# ======================================================================================= Hydra
def main() -> None:
    """``prism-train`` console script (Hydra)."""
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import DictConfig, OmegaConf

    @hydra.main(config_path=str(CONF_DIR), config_name="train", version_base=None)
    def _main(dcfg: DictConfig) -> None:
        values = OmegaConf.to_container(dcfg, resolve=True)
        cfg = TrainConfig.from_dict(values)  # fails here, before any work, on a bad value
        run_dir = HydraConfig.get().runtime.output_dir
        metrics = train(cfg, run_dir)
        print(json.dumps({k: v for k, v in metrics.items() if isinstance(v, (int, float))}, indent=1))

    _main()


def compose_config(overrides: list[str] | tuple[str, ...] = ()) -> TrainConfig:
    """``conf/train.yaml`` with Hydra ``overrides`` (``["policy=prism", "ppo.lr=1e-4"]``), validated."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        values = OmegaConf.to_container(compose(config_name="train", overrides=list(overrides)), resolve=True)
    return TrainConfig.from_dict(values)


# ================================================================================== benchmarks
def bench_throughput(argv: list[str] | None = None) -> dict[str, Any]:
    """End-to-end training frames/s on the real env: ``python -m prism_rl.bench train [options]``.

    Runs ``--warmup + --updates`` PPO updates per variant with ``conf/train.yaml`` defaults (plus
    ``--set`` overrides) and reports the median over the measured updates of: ``fps`` (collection +
    optimisation, what a training run achieves), ``fps_collect`` (collection alone, or the wait for
    the worker's batch with ``collector=async``).
    """
    import argparse
    import tempfile

    ap = argparse.ArgumentParser(prog="python -m prism_rl.bench train", description=bench_throughput.__doc__)
    ap.add_argument("--variants", nargs="+", default=["height", "prism"], choices=list(VARIANTS_ALL))
    ap.add_argument("--collectors", nargs="+", default=["sync", "async"], choices=list(COLLECTORS))
    ap.add_argument("--updates", type=int, default=5, help="measured updates")
    ap.add_argument("--warmup", type=int, default=1, help="updates discarded first")
    ap.add_argument("--encoder", default=None, help="encoder checkpoint for prism (default: untrained)")
    ap.add_argument("--set", nargs="*", default=[], help="extra Hydra overrides, e.g. ppo.num_envs=64")
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    args = ap.parse_args(argv)
    results = []
    for variant in args.variants:
        for collector in args.collectors:
            over = [f"policy={variant}", f"collector={collector}", "logger=none", "progress=false", "eval.every=0",
                    *args.set]
            if variant == "prism":
                over.append(f"encoder.checkpoint={args.encoder}" if args.encoder else "encoder.untrained=true")
            cfg = compose_config(over)
            cfg.total_frames = (args.warmup + args.updates) * cfg.ppo.frames_per_batch
            with tempfile.TemporaryDirectory() as run_dir:
                train(cfg, run_dir)
                rows = [json.loads(line) for line in (Path(run_dir) / "metrics.jsonl").read_text().splitlines()]
            rows = rows[args.warmup:]
            row = {"policy": variant, "collector": collector, "num_envs": cfg.ppo.num_envs,
                   "frames_per_update": cfg.ppo.frames_per_batch, "epochs": cfg.ppo.epochs,
                   "minibatches": cfg.ppo.minibatches,
                   "fps": float(np.median([r["fps"] for r in rows])),
                   "fps_collect": float(np.median([r["fps_collect"] for r in rows])),
                   "updates": len(rows)}
            results.append(row)
            print(f"policy={variant:7s} collector={collector:5s} frames/s {row['fps']:7.0f} "
                  f"(collection {row['fps_collect']:7.0f})", flush=True)
    out = {"command": "python -m prism_rl.bench train " + " ".join(argv or sys.argv[1:]),
           "torch_threads": torch.get_num_threads(), "results": results}
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    return out


def bench_learning(argv: list[str] | None = None) -> dict[str, Any]:
    """Learning curves: ``python -m prism_rl.bench learning [options]``.

    Trains each ``--variants`` policy for ``--frames`` frames in the ``train`` setting (``conf/train.yaml``
    defaults plus ``--set`` overrides), evaluating every ``--eval-every`` updates on held-out seeds, then
    evaluates the final policy on ``--final-episodes`` held-out episodes. Writes to ``--out``:
    ``success_curve.png`` (training-window and evaluation success rate against frames),
    ``results.json`` and ``results.md`` (final numbers and the exact command); run directories under
    ``--runs``.
    """
    import argparse

    ap = argparse.ArgumentParser(prog="python -m prism_rl.bench learning", description=bench_learning.__doc__)
    ap.add_argument("--variants", nargs="+", default=["height", "prism"], choices=list(VARIANTS_ALL))
    ap.add_argument("--frames", type=float, default=5e6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--encoder", default=None, help="phase-1 encoder checkpoint (required for prism)")
    ap.add_argument("--eval-every", type=int, default=25, help="updates between evaluations")
    ap.add_argument("--eval-episodes", type=int, default=32)
    ap.add_argument("--final-episodes", type=int, default=200)
    ap.add_argument("--collector", default="async", choices=list(COLLECTORS))
    ap.add_argument("--set", nargs="*", default=[], help="extra Hydra overrides")
    ap.add_argument("--runs", default="outputs/policy/bench_learning")
    ap.add_argument("--out", default="docs/learning")
    ap.add_argument("--resume", action="store_true", help="continue killed runs")
    args = ap.parse_args(argv)
    if "prism" in args.variants and args.encoder is None:
        raise SystemExit("bench learning: policy=prism needs --encoder PATH (a phase-1 encoder checkpoint)")
    out_dir, runs_dir = Path(args.out), Path(args.runs)
    out_dir.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {}
    curves: dict[str, tuple[list, list, list, list]] = {}
    for variant in args.variants:
        over = [f"policy={variant}", f"seed={args.seed}", f"collector={args.collector}", "progress=true",
                f"eval.every={args.eval_every}", f"eval.episodes={args.eval_episodes}",
                f"run_name={variant}_seed{args.seed}", f"resume={str(args.resume).lower()}", *args.set]
        if variant == "prism":
            over.append(f"encoder.checkpoint={args.encoder}")
        cfg = compose_config(over)
        cfg.total_frames = int(args.frames)
        run_dir = runs_dir / cfg.run_name
        with PolicyTrainer(cfg, run_dir) as trainer:
            trainer.train()
            final = _final_evaluation(trainer, args.final_episodes)
        rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
        evals = [json.loads(line) for line in (run_dir / "eval.jsonl").read_text().splitlines()]
        curves[variant] = ([r["frames"] for r in rows], [r.get("episode/success_rate", float("nan")) for r in rows],
                           [e["frames"] for e in evals], [e["success_rate"] for e in evals])
        results[variant] = {"frames": rows[-1]["frames"], "train_seconds": training_seconds(rows), "final_eval": final,
                            "run_dir": str(run_dir)}
        print(f"{variant}: final success {final['success_rate']:.3f} over {final['episodes']:.0f} episodes",
              flush=True)
    command = "python -m prism_rl.bench learning " + " ".join(argv if argv is not None else sys.argv[1:])
    payload = {"command": command, "results": results}
    (out_dir / "results.json").write_text(json.dumps(payload, indent=2) + "\n")
    _write_learning_markdown(out_dir / "results.md", payload)
    _plot_curves(out_dir / "success_curve.png", curves)
    return payload


def training_seconds(rows: Sequence[Mapping[str, Any]]) -> float:
    """Seconds of collection + optimisation in a run, from its ``metrics.jsonl`` rows (each row's
    ``fps`` is that update's frames over its collect + optimise time), so resumed runs add up."""
    total, previous = 0.0, 0
    for row in rows:
        frames = row["frames"] - previous
        previous = row["frames"]
        if row.get("fps"):
            total += frames / row["fps"]
    return total


def _final_evaluation(trainer: PolicyTrainer, episodes: int, chunk: int = 50) -> dict[str, float]:
    """``episodes`` held-out episodes (scenario seeds ``eval.seed + 1 + i``, ``chunk`` envs at a time)."""
    cfg = trainer.cfg
    window = EpisodeWindow(episodes)
    for i in range(math.ceil(episodes / chunk)):
        n = min(chunk, episodes - i * chunk)
        seed = cfg.eval.seed + 1 + i
        env = build_env(cfg, n, seed, trainer.net, trainer.encoder, trainer.env_factory)
        trainer.net.eval()
        evaluate_policy(env, trainer.net.actor, n, cfg.eval.max_steps, seed=seed, window=window)
        env.close()
    out = window.summary()  # an episode still running after eval.max_steps is not counted
    out["episodes"] = float(window.total)
    return out


def _write_learning_markdown(path: Path, payload: Mapping[str, Any]) -> None:
    lines = ["# Learning benchmark", "", "```", payload["command"], "```", "",
             "| policy | frames | training time (h) | success | collision (human) | collision (obstacle) | timeout |"
             " nav time (s) | path length (m) |", "|---|---|---|---|---|---|---|---|---|"]
    for variant, r in payload["results"].items():
        f = r["final_eval"]
        lines.append(
            f"| {variant} | {r['frames']:.3g} | {r['train_seconds'] / 3600:.2f} | {f['success_rate']:.3f} | "
            f"{f['collision_human_rate']:.3f} | {f['collision_obstacle_rate']:.3f} | {f['timeout_rate']:.3f} | "
            f"{f.get('nav_time', float('nan')):.2f} | {f.get('path_length', float('nan')):.2f} |")
    lines += ["", f"Final evaluation: {int(next(iter(payload['results'].values()))['final_eval']['episodes'])} "
              "held-out episodes per policy, deterministic actions. Training time: collection and "
              "optimisation summed over the run's updates (resumed sessions included; periodic "
              "evaluations excluded).", ""]
    path.write_text("\n".join(lines))


def _plot_curves(path: Path, curves: Mapping[str, tuple[list, list, list, list]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for i, (variant, (f, s, ef, es)) in enumerate(curves.items()):
        color = f"C{i}"
        ax.plot(np.asarray(f) / 1e6, s, color=color, alpha=0.5, label=f"{variant} (training episodes)")
        ax.plot(np.asarray(ef) / 1e6, es, "o-", color=color, label=f"{variant} (held-out eval)")
    ax.axhline(0.5, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("frames (millions)")
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
