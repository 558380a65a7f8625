"""Policies to evaluate: trained checkpoints (through an adapter over ``prism_rl.train``)
and two checkpoint-free references (uniform random, a scripted goal seeker).

Everything evaluated is described by a :class:`PolicyBundle`: the module that writes ``"action"``
and a factory of the env it needs (the base :class:`~prism_rl.envs.CrowdNavEnv` replaying the
evaluation scenarios, plus, for a checkpoint, the trainer's transforms: PRISM transforms for
``prism``, ``InitTracker`` and the GRU primer).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from prism_rl import keys
from prism_rl.eval.config import CHECKPOINT_VARIANTS, GoalPolicyConfig
from prism_rl.validation import ConfigError

__all__ = ["PolicyBundle", "RandomPolicy", "GoalSeekingPolicy", "reference_policy", "load_checkpoint_policy",
           "merge_env_config"]


@dataclass
class PolicyBundle:
    """A policy and the env it runs in.

    Attributes:
        policy: reads the env tensordict ``[E]``, writes ``"action"`` ``[E]`` (discrete) or ``[E, 2]``.
        make_env: ``(num_envs, scenarios) -> env`` replaying ``scenarios`` (a list of
            :class:`~prism_rl.sim.Scenario`), with whatever transforms the policy reads.
        variant: ``height`` | ``prism`` | ``oracle`` | ``random`` | ``goal``.
        train_seed: the training seed recorded in the checkpoint (None for reference policies).
        info: provenance (checkpoint path, frames trained, training eval seed, ...).
    """

    policy: Callable
    make_env: Callable
    variant: str
    train_seed: int | None = None
    info: dict = field(default_factory=dict)


def merge_env_config(train_env: Mapping[str, Any] | None, eval_env: Mapping[str, Any]) -> dict[str, Any]:
    """The evaluation env mapping: the training env's overrides updated with the evaluation file's.

    The evaluation file (``conf/env/<setting>.yaml``) sets ``setting`` and the human / box ranges;
    other training overrides the network depends on (``lidar_rays``, ``action_space``, ...) carry over.
    """
    merged = {k: v for k, v in dict(train_env or {}).items() if k != "name"}
    merged.update({k: v for k, v in dict(eval_env).items() if k != "name"})
    return merged


def _crowd_env_factory(env_cfg: Mapping[str, Any], device: str, eval_seed: int) -> Callable:
    def make(num_envs: int, scenarios, privileged: bool = False):
        from prism_rl.envs import make_env

        return make_env(dict(env_cfg), num_envs=num_envs, seed=eval_seed, device=device, scenarios=scenarios,
                        privileged=privileged)

    return make


class RandomPolicy(TensorDictModuleBase):
    """Uniform random discrete actions (``[E]`` int64 in ``[0, num_actions)``) from a seeded generator."""

    in_keys: list = []
    out_keys = [keys.ACTION]

    def __init__(self, num_actions: int = 9, seed: int = 0):
        super().__init__()
        if not isinstance(num_actions, int) or num_actions < 1:
            raise ValueError(f"num_actions={num_actions!r} must be an int >= 1")
        self.num_actions = num_actions
        self.generator = torch.Generator().manual_seed(int(seed))

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        action = torch.randint(0, self.num_actions, td.batch_size, generator=self.generator)
        td.set(keys.ACTION, action.to(td.device))
        return td


class GoalSeekingPolicy(TensorDictModuleBase):
    """Scripted reference: turn toward the goal and drive, ignoring humans and furniture.

    Reads ``("observation", "robot")`` ``[E, 5]`` = ``[px, py, gx, gy, theta]`` and
    ``("observation", "robot_velocity")`` ``[E, 2]`` = ``[v, omega]``; writes the discrete action
    ``[E]`` whose ``(dv, dw)`` increments (``action_dv[i // 3]``, ``action_dw[i % 3]``) move
    ``(v, omega)`` toward ``(v_max * max(cos e, 0) ** p, clip(k * e, +-w_max))`` with ``e`` the
    heading error. Gains: :class:`~prism_rl.eval.config.GoalPolicyConfig`.
    """

    in_keys = [keys.OBS_ROBOT, keys.OBS_ROBOT_VELOCITY]
    out_keys = [keys.ACTION]

    def __init__(self, sim_config, config: GoalPolicyConfig | None = None):
        super().__init__()
        if sim_config.action_space != "discrete":
            raise ValueError(f"variant=goal needs env.action_space=discrete, got {sim_config.action_space!r}")
        self.cfg = config or GoalPolicyConfig()
        self.v_max, self.w_max = float(sim_config.v_max), float(sim_config.w_max)
        self.dv = torch.tensor(sim_config.action_dv, dtype=torch.float32)
        self.dw = torch.tensor(sim_config.action_dw, dtype=torch.float32)

    def _choose(self, desired: torch.Tensor, current: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
        """Index into ``steps`` [3] of the increment bringing ``current`` closest to ``desired`` [E]."""
        tol = self.cfg.tolerance_fraction * steps.abs().max()
        err = desired - current
        err = torch.where(err.abs() < tol, torch.zeros_like(err), err)
        return (current[:, None] + steps[None, :] - (current + err)[:, None]).abs().argmin(-1)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        robot = td.get(keys.OBS_ROBOT).float().cpu()
        vel = td.get(keys.OBS_ROBOT_VELOCITY).float().cpu()
        heading = torch.atan2(robot[:, 3] - robot[:, 1], robot[:, 2] - robot[:, 0])
        err = torch.remainder(heading - robot[:, 4] + math.pi, 2 * math.pi) - math.pi
        w_des = (self.cfg.heading_gain * err).clamp(-self.w_max, self.w_max)
        v_des = self.v_max * torch.cos(err).clamp_min(0.0) ** self.cfg.speed_cos_power
        iv = self._choose(v_des, vel[:, 0], self.dv)
        iw = self._choose(w_des, vel[:, 1], self.dw)
        td.set(keys.ACTION, (iv * len(self.dw) + iw).to(torch.int64).to(td.device))
        return td


def reference_policy(variant: str, env_cfg: Mapping[str, Any], *, device: str = "cpu", eval_seed: int = 0,
                     seed: int = 0, goal_config: GoalPolicyConfig | None = None) -> PolicyBundle:
    """``random`` or ``goal`` as a :class:`PolicyBundle` on the plain env (no transforms)."""
    from prism_rl.sim import make_config

    values = dict(env_cfg)
    setting = values.pop("setting", "train")
    values.pop("name", None)
    sim_config = make_config(setting, **values)
    if variant == "random":
        if sim_config.action_space != "discrete":
            raise ValueError(f"variant=random needs env.action_space=discrete, got {sim_config.action_space!r}")
        policy = RandomPolicy(len(sim_config.action_dv) * len(sim_config.action_dw), seed=seed)
    elif variant == "goal":
        policy = GoalSeekingPolicy(sim_config, goal_config)
    else:
        raise ValueError(f"reference policy {variant!r} unknown; allowed: random, goal")
    return PolicyBundle(policy, _crowd_env_factory(env_cfg, device, eval_seed), variant, None, {})


# ======================================================================= checkpoint adapter
@dataclass(frozen=True)
class _EnvRecipe:
    """What :func:`prism_rl.train.rollout.build_env` reads of a training config, rebuilt from a
    checkpoint's ``evaluation`` record: the env mapping, the device, the PRISM transforms' options
    and the policy variant with its input control."""

    env: dict
    device: str
    prism: dict
    policy: Any


@dataclass(frozen=True)
class _Variant:
    variant: str
    input_control: str = "none"


def load_checkpoint_policy(path: str, eval_env: Mapping[str, Any], *, device: str = "cpu", eval_seed: int = 0,
                           encoder_checkpoint: str | None = None) -> PolicyBundle:
    """Rebuild a ``prism-train`` checkpoint's actor and its env for evaluation.

    Adapter over :mod:`prism_rl.train` (``load_policy``, ``build_env``): the network comes from the
    checkpoint's signature config and weights (``torch.load(weights_only=True)`` there), its env
    wrapper from the checkpoint's ``evaluation`` record (variant, env mapping, PRISM transforms'
    options, encoder: :meth:`prism_rl.train.ppo.PolicyTrainer.evaluation_record`), with ``env``
    replaced by :func:`merge_env_config` and the base env built over the evaluation scenarios. A
    checkpoint without that record (``docs/results*/checkpoints/``) is read through its training
    config instead (:func:`_legacy_recipe`). For ``prism`` the frozen encoder is reloaded (from
    ``encoder_checkpoint`` when given) and its weight digest must equal the one the checkpoint was
    trained with; an untrained smoke-test encoder comes from the record's weights.

    Raises:
        ValueError: the checkpoint's variant is not a checkpoint variant, or the encoder differs.
        prism_rl.train.checkpoint.CheckpointError: the file is not a loadable policy checkpoint.
    """
    from prism_rl.sim import config_from_mapping
    from prism_rl.train.checkpoint import encoder_signature, load_policy, load_policy_checkpoint
    from prism_rl.train.rollout import build_env

    payload = load_policy_checkpoint(path, "cpu")
    signature = payload["signature"]
    variant = signature.get("variant")
    if variant not in CHECKPOINT_VARIANTS:
        raise ValueError(f"checkpoint {path}: variant {variant!r} unknown; allowed: {', '.join(CHECKPOINT_VARIANTS)}")
    record = payload.get("evaluation")
    train_env = dict((record or {}).get("env") or payload["config"].get("env") or {})
    env_cfg = merge_env_config(train_env, eval_env)
    sim = config_from_mapping(env_cfg, "env.")
    rays = sim.lidar_rays
    head = signature.get("config", {}).get("action_head")
    if head is not None and head != sim.action_space:
        raise ConfigError(f"env.action_space={sim.action_space!r} but the policy in checkpoint {path} has a {head!r} "
                          f"action head; evaluate it with env.action_space={head!r}")
    trained_rays = signature.get("config", {}).get("lidar_rays")
    if trained_rays is not None and trained_rays != rays:
        raise ConfigError(f"env.lidar_rays={rays} but the policy in checkpoint {path} reads {trained_rays} LiDAR rays "
                          f"(it was trained with env.lidar_rays={trained_rays}); evaluate it with that value")
    if record is not None:
        recipe, encoder, train_seed, train_eval_seed, encoder_path = _recorded_recipe(
            record, env_cfg, device, encoder_checkpoint, path)
    else:
        recipe, encoder, train_seed, train_eval_seed, encoder_path = _legacy_recipe(
            payload, env_cfg, device, encoder_checkpoint, path)

    probe = _crowd_env_factory(env_cfg, "cpu", eval_seed)(1, None)
    action_spec = probe.action_spec_unbatched
    probe.close()
    net, _ = load_policy(path, map_location="cpu", action_spec=action_spec)
    net = net.to(device).eval()

    if variant == "prism":
        saved = signature.get("encoder")
        current = encoder_signature(encoder)
        if saved is not None and saved.get("sha256") != current.get("sha256"):
            raise ValueError(
                f"checkpoint {path} was trained with encoder weights sha256 {saved.get('sha256')[:12]}..., "
                f"the encoder loaded from {encoder_path!r} has {current.get('sha256')[:12]}...: "
                "pass encoder_checkpoint=<the encoder this policy was trained with>")

    base_factory = _crowd_env_factory(env_cfg, device, eval_seed)

    def make_env(num_envs: int, scenarios):
        def factory(n, seed, dev, env_mapping):
            return base_factory(n, scenarios, privileged=bool(env_mapping.get("privileged", False)))

        return build_env(recipe, num_envs, eval_seed, net, encoder, factory)

    counters = payload.get("counters", {})
    info = {"checkpoint": str(path), "frames": int(counters.get("frames", 0)),
            "updates": int(counters.get("updates", 0)), "train_eval_seed": int(train_eval_seed),
            "train_setting": train_env.get("setting"), "train_env": train_env}
    return PolicyBundle(net.actor, make_env, variant, int(train_seed), info)


def _recorded_recipe(record: Mapping[str, Any], env_cfg: dict, device: str, encoder_checkpoint: str | None, path):
    """``(recipe, encoder, train seed, train eval seed, encoder path)`` from a checkpoint's ``evaluation`` record."""
    from prism_rl.train.rollout import load_frozen_encoder

    try:
        variant, seed, train_eval_seed = str(record["variant"]), int(record["seed"]), int(record["eval_seed"])
        input_control = str(record.get("input_control", "none"))  # a record without the field: none
        prism = dict(record.get("prism") or {})
        enc = record.get("encoder")
    except (KeyError, TypeError, ValueError) as err:
        from prism_rl.train.checkpoint import CheckpointError

        raise CheckpointError(f"refusing to load {path}: malformed 'evaluation' entry ({err})") from err
    encoder, encoder_path = None, None
    if variant == "prism":
        from prism_rl.train.config import EncoderRef

        enc = dict(enc or {})
        encoder_path = str(encoder_checkpoint) if encoder_checkpoint is not None else enc.get("checkpoint")
        if encoder_path is None and isinstance(enc.get("state_dict"), Mapping):  # an untrained smoke-test encoder
            from prism_rl.models import PrismEncoder, PrismEncoderConfig

            encoder = PrismEncoder(PrismEncoderConfig(**dict(enc.get("config") or {})))
            encoder.load_state_dict(enc["state_dict"])
            encoder.eval().requires_grad_(False)
            encoder = encoder.to(device)
        else:
            ref = EncoderRef(checkpoint=encoder_path, untrained=bool(enc.get("untrained", False)),
                             config=dict(enc.get("config") or {}))
            encoder = load_frozen_encoder(ref, device)
    return _EnvRecipe(env_cfg, device, prism, _Variant(variant, input_control)), encoder, seed, train_eval_seed, encoder_path


def _legacy_recipe(payload: Mapping[str, Any], env_cfg: dict, device: str, encoder_checkpoint: str | None, path):
    """The same for a checkpoint without an ``evaluation`` record (written before checkpoints held one,
    e.g. ``docs/results*/checkpoints/``): its training config is validated as a ``TrainConfig`` and an
    untrained encoder is drawn from the training seed exactly as the trainer drew it."""
    from prism_rl.train.config import TrainConfig
    from prism_rl.train.rollout import load_frozen_encoder

    config = dict(payload["config"])
    config.update(env=env_cfg, device=device, resume=False, logger="none", progress=False)
    if encoder_checkpoint is not None:
        config["encoder"] = {**dict(config.get("encoder") or {}), "checkpoint": str(encoder_checkpoint)}
    try:
        cfg = TrainConfig.from_dict(config)
    except ConfigError as err:  # the evaluation env (merged into the training config) does not fit
        raise ConfigError([f"checkpoint {path} with env {env_cfg}: {p}" for p in err.problems]) from None
    encoder = None
    if cfg.policy.variant == "prism":
        rng_state = torch.get_rng_state()
        try:
            torch.manual_seed(cfg.seed)  # an untrained encoder is drawn right after this in the trainer
            encoder = load_frozen_encoder(cfg.encoder, device)
        finally:
            torch.set_rng_state(rng_state)
    return cfg, encoder, cfg.seed, cfg.eval.seed, cfg.encoder.checkpoint
