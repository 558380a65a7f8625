"""The HEIGHT actor-critic as TensorDict modules, in three input variants.

The network of HEIGHT (Liu et al., "HEIGHT: Heterogeneous Interaction Graph Transformer for Robot
Navigation in Crowded and Constrained Environments", 2024)::

    robot node  -> Linear(R_in, 64)+ReLU ----------------------+--> Linear(64, 32)+ReLU ------+
    humans [K,F]-> Linear(F, 128)+ReLU -> self-attention(8 heads,        |                    |
                   key padding mask) -> Linear(128, 64)+ReLU --> robot-human attention     concat (128)
                                          (query: robot 64, 1 head, masked softmax)          |
                                          -> weighted sum (64) -> Linear(64, 32)+ReLU -------+
    LiDAR [R]   -> Conv1d 1-16-32-32-32 (k 10/5/5/5, s 2, ReLU) -> Linear(., 64)+ReLU -------+
                                                                                             v
                                                      GRU(128), hidden reset on ``is_init``
                                                   /                                 \\
                         actor MLP 256-256 tanh -> Categorical(9)       critic MLP 256-256 tanh -> 1
                         (or TanhNormal over (v, omega))

The variants differ only in the per-human feature row ``F``:

- ``height``: ``[rel px, rel py, vx, vy]`` (``F = 4``, the baseline);
- ``prism``: ``[geometry ; Linear(D -> 8)(z) ; alpha]`` (``F = 13``) where ``z`` and ``alpha`` come from
  ``("prism", "z")`` ``[*, A, D]`` and ``("prism", "alpha")`` ``[*, A]`` (written by the PRISM transforms)
  joined to each row through ``("observation", "human_slot")``. ``z`` is detached inside the network:
  the PPO gradient trains the projection and never reaches the encoder;
- ``oracle``: ``[geometry ; mu]`` (``F = 5``) with the true stiffness ``("agents", "stiffness")``
  ``[*, A]`` joined the same way: the control the paper lacks;
- ``oracle_vis``: ``[geometry ; mu ; sees]`` (``F = 6``): the oracle plus the privileged flag
  ``("agents", "sees_robot")`` ``[*, A]`` (1 if the human reacts to the robot), what the headroom
  planner is told besides mu;
- ``vis``: ``[geometry ; sees]`` (``F = 5``): the flag alone.

Input scaling (``input_scaling``): ``none`` feeds metres, m/s and mu as they are; ``standard`` puts
every column on a common scale: positions and distances divided by ``position_scale``, velocities by
``velocity_scale``, the turn rate by ``turn_scale``, mu as ``(mu - stiffness_mean) / stiffness_std``,
the flag as ``2 * sees - 1``, and ``z`` standardised per dimension with the encoder's statistics
(:meth:`HeightEmbedding.set_style_statistics`, from the encoder checkpoint) before the projection;
a human without an estimate yet (``z = 0``) gets the zero standardised vector, the mean style.
``time_input=True`` appends ``("observation", "time_left")`` ``[*, 1]`` (the share of the time
limit left) to the robot node: the time-aware policy for a time limit that is part of the task.

Robot node: with ``robot_features="goal_frame"`` (the default) ``[px, py, gx, gy, theta]`` and
``[v, omega]`` become ``[gx_r, gy_r, |g - p|, v, omega]`` with the goal expressed in the robot frame
(x forward, y left), which makes the policy invariant to where in the arena the episode happens;
``robot_features="raw"`` feeds ``[px, py, gx, gy, theta, v, omega]`` unchanged. The choice is the same
for all variants.

Masking: padded rows are zeroed before anything reads them, keys of padded rows are masked in the
human-human attention and get weight exactly zero in the robot-human attention, so their content never
changes an output. An env with no visible human gets a zero crowd vector (no NaN from an all-masked
softmax).

All modules accept any leading batch shape ``[*B]`` (``[N]`` while collecting, ``[N, T]`` in the loss
under :class:`torchrl.modules.set_recurrent_mode`).

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from prism_rl.models.height import HeightConfig, HeightActorCritic
    >>> net = HeightActorCritic(HeightConfig(variant="height"))
    >>> td = TensorDict({"observation": {
    ...     "robot": torch.zeros(3, 5), "robot_velocity": torch.zeros(3, 2),
    ...     "humans": torch.zeros(3, 14, 4), "human_mask": torch.zeros(3, 14, dtype=torch.bool),
    ...     "human_slot": torch.full((3, 14), -1), "lidar": torch.full((3, 180), 5.0)},
    ...     "is_init": torch.ones(3, 1, dtype=torch.bool)}, batch_size=[3])
    >>> out = net.actor(td)
    >>> out["action"].shape, out["action_log_prob"].shape, out[("next", "recurrent_state")].shape
    (torch.Size([3]), torch.Size([3]), torch.Size([3, 1, 128]))
    >>> net.critic(td)["state_value"].shape
    torch.Size([3, 1])
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any, Sequence

import torch
import torch.nn.functional as F
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded, Categorical as CategoricalSpec, TensorSpec
from torchrl.modules import (
    MLP,
    ActorValueOperator,
    GRUModule,
    ProbabilisticActor,
    TanhNormal,
    ValueOperator,
)
from torch.distributions import Categorical as CategoricalDist

from prism_rl.validation import Checker, from_mapping
from prism_rl.keys import (
    ACTION,
    AGENTS_SEES_ROBOT,
    AGENTS_STIFFNESS,
    OBS_HUMAN_MASK,
    OBS_HUMAN_SLOT,
    OBS_HUMANS,
    OBS_LIDAR,
    OBS_ROBOT,
    OBS_ROBOT_VELOCITY,
    OBS_TIME_LEFT,
    PRISM_ALPHA,
    PRISM_Z,
)

__all__ = [
    "VARIANTS",
    "INPUT_SCALINGS",
    "INPUT_CONTROLS",
    "ACTION_HEADS",
    "ROBOT_FEATURES",
    "EMBEDDING_KEY",
    "FEATURES_KEY",
    "RECURRENT_STATE_KEY",
    "IS_INIT_KEY",
    "STATE_VALUE_KEY",
    "HeightConfig",
    "HeightEmbedding",
    "HeightActorCritic",
    "make_height_actor_critic",
    "variant_in_keys",
    "variant_extra_keys",
    "variant_needs_privileged",
    "min_lidar_rays",
]

#: Policy input variants (config ``policy.variant``).
VARIANTS = ("height", "prism", "oracle", "oracle_vis", "vis")
#: Input scalings (config ``policy.input_scaling``).
INPUT_SCALINGS = ("none", "standard")
#: Controls of the per-human inputs (config ``policy.input_control``).
INPUT_CONTROLS = ("none", "shuffled")
#: extra per-agent inputs of each variant, after ``human_slot`` (the row width each adds)
_VARIANT_EXTRAS = {"height": (), "prism": (PRISM_Z, PRISM_ALPHA), "oracle": (AGENTS_STIFFNESS,),
                   "oracle_vis": (AGENTS_STIFFNESS, AGENTS_SEES_ROBOT), "vis": (AGENTS_SEES_ROBOT,)}
#: Action heads (config ``policy.action_head``).
ACTION_HEADS = ("discrete", "continuous")
#: Robot-node featurisations (config ``policy.robot_features``).
ROBOT_FEATURES = ("goal_frame", "raw")

#: ``[*B, 128]`` concatenation [robot | crowd | lidar] that enters the GRU.
EMBEDDING_KEY = ("height", "embedding")
#: ``[*B, gru_hidden]`` GRU output read by both heads.
FEATURES_KEY = ("height", "features")
#: ``[*B, num_layers, gru_hidden]`` recurrent state, primed on the env by :meth:`HeightActorCritic.make_primer`.
RECURRENT_STATE_KEY = "recurrent_state"
#: ``[*B, 1]`` bool, written by :class:`torchrl.envs.InitTracker`.
IS_INIT_KEY = "is_init"
STATE_VALUE_KEY = "state_value"
LOGITS_KEY = "logits"
LOC_KEY = "loc"
SCALE_KEY = "scale"


@dataclass
class HeightConfig:
    """Hyperparameters of the HEIGHT actor-critic (mirrored by ``conf/policy/*.yaml``).

    Attributes:
        variant: ``height`` (geometry only), ``prism`` (+ projected style vector and confidence),
            ``oracle`` (+ true stiffness mu), ``oracle_vis`` (+ mu and who sees the robot) or ``vis``
            (+ who sees the robot).
        action_head: ``discrete`` (Categorical over ``num_actions``, HEIGHT's 9 (dv, dw) increments) or
            ``continuous`` (TanhNormal over ``continuous_low``..``continuous_high``, or the env's
            bounded action spec when one is given to the builder).
        num_actions: size of the discrete action set.
        continuous_low / continuous_high: fallback bounds of the continuous action (v m/s, omega rad/s).
        robot_features: ``goal_frame`` or ``raw`` (see the module docstring).
        human_geometry_dim: per-human geometric features ``[rel px, rel py, vx, vy]``.
        style_dim: ``D``, size of ``("prism", "z")`` (must match the encoder; ``prism`` only).
        style_proj_dim: size of the learnt projection of ``z`` (the paper's 8).
        robot_embed_dim: robot node embedding, also the robot-human attention query input.
        robot_out_dim: robot share of the GRU input.
        human_embed_dim / human_heads: human-human self-attention width and heads.
        human_out_dim: per-human embedding after the self-attention.
        attn_dim: robot-human attention key/query size.
        crowd_out_dim: crowd share of the GRU input.
        lidar_rays: number of LiDAR ranges ``R``.
        lidar_scale: metres; ranges are divided by this before the convolutions.
        lidar_channels / lidar_kernels / lidar_strides: the Conv1d stack.
        lidar_out_dim: LiDAR share of the GRU input.
        gru_hidden: GRU hidden size; ``gru_layers`` its depth.
        actor_cells / critic_cells: hidden widths of the tanh MLP heads.
        input_scaling: ``none`` or ``standard`` (see the module docstring).
        position_scale / velocity_scale / turn_scale: metres, m/s, rad/s that ``standard`` maps to 1.
        stiffness_mean / stiffness_std: what ``standard`` centres and divides mu by.
        time_input: append the share of the time limit left to the robot node.
        input_control: ``none`` or ``shuffled``: the env permutes the variant's per-human inputs (mu,
            the visibility flag, z and alpha) among the humans of each env, one permutation per episode
            (:func:`prism_rl.train.rollout.build_env`), in training and evaluation alike. The network
            is unchanged: the control keeps the column and its distribution but not whose it is
            (``height`` has no such input, so the option changes nothing there).
        init_gain: orthogonal-init gain of hidden linear layers of the heads.
        actor_out_gain / critic_out_gain: orthogonal-init gain of the output layers (small actor gain
            gives a near-uniform initial policy).
    """

    variant: str = "height"
    action_head: str = "discrete"
    num_actions: int = 9
    continuous_low: tuple[float, float] = (-0.5, -1.0)
    continuous_high: tuple[float, float] = (0.5, 1.0)
    robot_features: str = "goal_frame"
    human_geometry_dim: int = 4
    style_dim: int = 128
    style_proj_dim: int = 8
    robot_embed_dim: int = 64
    robot_out_dim: int = 32
    human_embed_dim: int = 128
    human_heads: int = 8
    human_out_dim: int = 64
    attn_dim: int = 64
    crowd_out_dim: int = 32
    lidar_rays: int = 180
    lidar_scale: float = 5.0
    lidar_channels: tuple[int, ...] = (16, 32, 32, 32)
    lidar_kernels: tuple[int, ...] = (10, 5, 5, 5)
    lidar_strides: tuple[int, ...] = (2, 2, 2, 2)
    lidar_out_dim: int = 64
    gru_hidden: int = 128
    gru_layers: int = 1
    actor_cells: tuple[int, ...] = (256, 256)
    critic_cells: tuple[int, ...] = (256, 256)
    init_gain: float = math.sqrt(2.0)
    actor_out_gain: float = 0.01
    critic_out_gain: float = 1.0
    input_scaling: str = "none"
    position_scale: float = 3.0
    velocity_scale: float = 0.5
    turn_scale: float = 1.0
    stiffness_mean: float = 0.5
    stiffness_std: float = 0.2887
    time_input: bool = False
    input_control: str = "none"

    def __post_init__(self) -> None:
        self.validate()

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "HeightConfig":
        """Build from a (Hydra) mapping, refusing unknown field names."""
        return from_mapping(cls, values, "policy")

    def to_dict(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    def validate(self, prefix: str = "policy.") -> None:
        """Types and finiteness (from the annotations), choices, sizes and the Conv1d stack's length;
        raises :class:`~prism_rl.validation.ConfigError` naming each bad field and what is allowed."""
        c = Checker(self, prefix).types()
        c.one_of("variant", VARIANTS)
        c.one_of("action_head", ACTION_HEADS)
        c.one_of("robot_features", ROBOT_FEATURES)
        c.one_of("input_scaling", INPUT_SCALINGS)
        c.one_of("input_control", INPUT_CONTROLS)
        c.positive("position_scale", "velocity_scale", "turn_scale", "stiffness_std")
        c.positive("num_actions", "human_geometry_dim", "style_dim", "style_proj_dim", "robot_embed_dim",
                   "robot_out_dim", "human_embed_dim", "human_heads", "human_out_dim", "attn_dim",
                   "crowd_out_dim", "lidar_rays", "lidar_out_dim", "gru_hidden", "gru_layers", "lidar_scale")
        c.nonnegative("init_gain", "actor_out_gain", "critic_out_gain")
        for name in ("lidar_channels", "lidar_kernels", "lidar_strides", "actor_cells", "critic_cells"):
            c.require(len(getattr(self, name)) > 0 and min(getattr(self, name)) > 0, name,
                      "must be a non-empty list of integers > 0")
        c.done()
        c.require(self.human_embed_dim % self.human_heads == 0, "human_embed_dim",
                  f"must be divisible by {prefix}human_heads={self.human_heads}")
        n = len(self.lidar_channels)
        if c.require(len(self.lidar_kernels) == n and len(self.lidar_strides) == n, "lidar_kernels",
                     f"and {prefix}lidar_strides={list(self.lidar_strides)} must be as long as "
                     f"{prefix}lidar_channels={list(self.lidar_channels)}"):
            need = min_lidar_rays(self.lidar_kernels, self.lidar_strides)
            c.require(self.lidar_rays >= need, "lidar_rays",
                      f"too short for the Conv1d stack (kernels {list(self.lidar_kernels)}, strides "
                      f"{list(self.lidar_strides)}): needs >= {need} rays")
        c.require(len(self.continuous_low) == len(self.continuous_high)
                  and all(lo < hi for lo, hi in zip(self.continuous_low, self.continuous_high)),
                  "continuous_low", f"must be element-wise below {prefix}continuous_high={list(self.continuous_high)}")
        c.done()

    @property
    def human_feature_dim(self) -> int:
        """``F``: per-human row width for this variant."""
        # one value per extra per-agent input (prism: z projected to style_proj_dim values, and alpha)
        extra = self.style_proj_dim + 1 if self.variant == "prism" else len(_VARIANT_EXTRAS[self.variant])
        return self.human_geometry_dim + extra

    @property
    def robot_feature_dim(self) -> int:
        return (5 if self.robot_features == "goal_frame" else 7) + int(self.time_input)


def variant_extra_keys(variant: str) -> tuple:
    """The per-agent keys ``[*B, A(, D)]`` that ``variant`` adds to each human's row (after ``human_slot``)."""
    if variant not in VARIANTS:
        raise ValueError(f"policy.variant={variant!r} unknown; allowed: {', '.join(VARIANTS)}")
    return _VARIANT_EXTRAS[variant]


def variant_in_keys(variant: str, time_input: bool = False) -> list:
    """The TensorDict keys the embedding of ``variant`` reads (besides ``is_init`` and the GRU state),
    in the order of :meth:`HeightEmbedding.forward`'s arguments."""
    if variant not in VARIANTS:
        raise ValueError(f"policy.variant={variant!r} unknown; allowed: {', '.join(VARIANTS)}")
    keys = [OBS_ROBOT, OBS_ROBOT_VELOCITY, OBS_HUMANS, OBS_HUMAN_MASK, OBS_LIDAR]
    if time_input:
        keys.append(OBS_TIME_LEFT)
    if variant != "height":
        keys += [OBS_HUMAN_SLOT, *_VARIANT_EXTRAS[variant]]
    return keys


def variant_needs_privileged(variant: str) -> bool:
    """Whether ``variant`` reads ground truth only ``CrowdNavEnv(privileged=True)`` outputs
    (``oracle``, ``oracle_vis``, ``vis``).

    Examples:
        >>> variant_needs_privileged("height"), variant_needs_privileged("oracle")
        (False, True)
    """
    from prism_rl.keys import PRIVILEGED_KEYS

    if variant not in _VARIANT_EXTRAS:
        raise ValueError(f"policy.variant={variant!r} unknown; allowed: {', '.join(VARIANTS)}")
    return any(key in PRIVILEGED_KEYS for key in _VARIANT_EXTRAS[variant])


def _conv_out_len(length: int, kernels: Sequence[int], strides: Sequence[int]) -> int:
    for k, s in zip(kernels, strides):
        length = (length - k) // s + 1
    return length


def min_lidar_rays(kernels: Sequence[int], strides: Sequence[int]) -> int:
    """The fewest LiDAR rays the Conv1d stack turns into at least one output position."""
    length = 1
    for k, s in reversed(list(zip(kernels, strides))):
        length = (length - 1) * s + k
    return length


def _gather_slots(values: torch.Tensor, slot: torch.Tensor) -> torch.Tensor:
    """Per-row values from per-agent values.

    Args:
        values: ``[*B, A, *E]`` per agent slot.
        slot: ``[*B, K]`` int64 agent slot of each row (-1 for padding; clamped, mask afterwards).

    Returns:
        ``[*B, K, *E]``.
    """
    idx = slot.clamp(min=0, max=values.shape[slot.dim() - 1] - 1)
    extra = values.shape[slot.dim():]
    idx = idx.reshape(*idx.shape, *([1] * len(extra))).expand(*idx.shape, *extra)
    return values.gather(slot.dim() - 1, idx)


class HeightEmbedding(nn.Module):
    """Everything below the GRU: robot node, crowd attention and LiDAR, concatenated.

    ``forward(robot, robot_velocity, humans, human_mask, lidar, [time_left], *extra)`` (``time_left``
    with ``time_input`` only) with ``extra = (human_slot, z, alpha)`` for ``prism``,
    ``(human_slot, stiffness)`` for ``oracle``, ``(human_slot, stiffness, sees_robot)`` for
    ``oracle_vis`` and ``(human_slot, sees_robot)`` for ``vis`` (:func:`variant_in_keys`).

    Shapes: robot ``[*B, 5]``, robot_velocity ``[*B, 2]``, humans ``[*B, K, 4]``, human_mask ``[*B, K]``,
    lidar ``[*B, R]``, time_left ``[*B, 1]``, human_slot ``[*B, K]``, z ``[*B, A, D]``, alpha ``[*B, A]``,
    stiffness ``[*B, A]``, sees_robot ``[*B, A]``.
    Returns ``[*B, robot_out_dim + crowd_out_dim + lidar_out_dim]``.

    With ``input_scaling="standard"`` and ``variant="prism"`` the buffers ``style_mean`` / ``style_std``
    ``[D]`` (part of the state dict) hold the encoder's statistics of ``z``.
    """

    def __init__(self, config: HeightConfig):
        super().__init__()
        c = self.config = config
        self.robot_embed = nn.Sequential(nn.Linear(c.robot_feature_dim, c.robot_embed_dim), nn.ReLU())
        self.robot_out = nn.Sequential(nn.Linear(c.robot_embed_dim, c.robot_out_dim), nn.ReLU())
        self.style_proj = nn.Linear(c.style_dim, c.style_proj_dim) if c.variant == "prism" else None
        if c.variant == "prism" and c.input_scaling == "standard":
            self.register_buffer("style_mean", torch.zeros(c.style_dim))
            self.register_buffer("style_std", torch.ones(c.style_dim))
        self.human_embed = nn.Sequential(nn.Linear(c.human_feature_dim, c.human_embed_dim), nn.ReLU())
        self.human_attn = nn.MultiheadAttention(c.human_embed_dim, c.human_heads, batch_first=True)
        self.human_out = nn.Sequential(nn.Linear(c.human_embed_dim, c.human_out_dim), nn.ReLU())
        self.query = nn.Linear(c.robot_embed_dim, c.attn_dim)
        self.key = nn.Linear(c.human_out_dim, c.attn_dim)
        self.crowd_out = nn.Sequential(nn.Linear(c.human_out_dim, c.crowd_out_dim), nn.ReLU())
        convs: list[nn.Module] = []
        channels = 1
        for out_ch, k, s in zip(c.lidar_channels, c.lidar_kernels, c.lidar_strides):
            convs += [nn.Conv1d(channels, out_ch, k, s), nn.ReLU()]
            channels = out_ch
        self.lidar_conv = nn.Sequential(*convs)
        flat = channels * _conv_out_len(c.lidar_rays, c.lidar_kernels, c.lidar_strides)
        self.lidar_out = nn.Sequential(nn.Linear(flat, c.lidar_out_dim), nn.ReLU())

    @property
    def out_dim(self) -> int:
        c = self.config
        return c.robot_out_dim + c.crowd_out_dim + c.lidar_out_dim

    def set_style_statistics(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """The per-dimension mean and std ``[D]`` of ``z`` that ``input_scaling="standard"`` removes."""
        if not hasattr(self, "style_mean"):
            raise ValueError("style statistics need policy.variant='prism' and policy.input_scaling='standard'")
        mean, std = torch.as_tensor(mean).flatten(), torch.as_tensor(std).flatten()
        if mean.shape != self.style_mean.shape or std.shape != self.style_std.shape:
            raise ValueError(f"style statistics must have shape [{self.config.style_dim}] (policy.style_dim), "
                             f"got mean {list(mean.shape)} and std {list(std.shape)}")
        if not (torch.isfinite(mean).all() and torch.isfinite(std).all() and (std > 0).all()):
            raise ValueError("style statistics must be finite with std > 0")
        self.style_mean.copy_(mean)
        self.style_std.copy_(std)

    def robot_node(self, robot: torch.Tensor, robot_velocity: torch.Tensor) -> torch.Tensor:
        """``[*B, 5], [*B, 2] -> [*B, 5 or 7]`` (without the time input)."""
        c = self.config
        if c.input_scaling == "standard":
            v, w = robot_velocity.unbind(-1)
            robot_velocity = torch.stack([v / c.velocity_scale, w / c.turn_scale], -1)
        if c.robot_features == "raw":
            if c.input_scaling == "standard":
                robot = torch.cat([robot[..., :4] / c.position_scale, robot[..., 4:]], -1)
            return torch.cat([robot, robot_velocity], -1)
        px, py, gx, gy, theta = robot.unbind(-1)
        dx, dy = gx - px, gy - py
        cos, sin = torch.cos(theta), torch.sin(theta)
        gx_r = cos * dx + sin * dy
        gy_r = -sin * dx + cos * dy
        dist = torch.sqrt(dx * dx + dy * dy)
        goal = torch.stack([gx_r, gy_r, dist], -1)
        if c.input_scaling == "standard":
            goal = goal / c.position_scale
        return torch.cat([goal, robot_velocity], -1)

    def human_rows(self, humans: torch.Tensor, valid: torch.Tensor, extra: Sequence[torch.Tensor]):
        """``[*B, K, 4] -> [*B, K, F]``: geometry plus the variant's extra values, zero on padding."""
        c = self.config
        standard = c.input_scaling == "standard"
        if standard:
            humans = torch.cat([humans[..., :2] / c.position_scale, humans[..., 2:] / c.velocity_scale], -1)
        rows = [humans]
        if c.variant == "prism":
            slot, z, alpha = extra
            z_rows = _gather_slots(z.detach(), slot)  # detach: no gradient reaches the encoder
            a_rows = _gather_slots(alpha.detach(), slot)
            if standard:  # no estimate yet (z = 0): the mean style, zero after standardising
                z_rows = torch.where((z_rows != 0).any(-1, keepdim=True),
                                     (z_rows - self.style_mean) / self.style_std, 0.0)
            proj = self.style_proj(torch.where(valid.unsqueeze(-1), z_rows, 0.0))
            rows += [proj, a_rows.unsqueeze(-1)]
        elif c.variant in ("oracle", "oracle_vis", "vis"):
            slot, *per_agent = extra
            for key, values in zip(_VARIANT_EXTRAS[c.variant], per_agent):
                col = _gather_slots(values, slot).to(humans.dtype)
                if standard:
                    col = (col - c.stiffness_mean) / c.stiffness_std if key == AGENTS_STIFFNESS else 2.0 * col - 1.0
                rows.append(col.unsqueeze(-1))
        out = torch.cat(rows, -1)
        # torch.where (not a product) so NaN/garbage in padded rows cannot leak
        return torch.where(valid.unsqueeze(-1), out, 0.0)

    def forward(self, robot, robot_velocity, humans, human_mask, lidar, *extra) -> torch.Tensor:
        c = self.config
        batch = robot.shape[:-1]
        expected = int(c.time_input) + (len(_VARIANT_EXTRAS[c.variant]) + 1 if c.variant != "height" else 0)
        if len(extra) != expected:
            raise TypeError(f"variant {c.variant!r} (time_input={c.time_input}) expects {expected} extra inputs, "
                            f"got {len(extra)}")
        time_left = None
        if c.time_input:
            time_left, *extra = extra
        valid = human_mask.bool()
        if c.variant != "height":
            valid = valid & (extra[0] >= 0)
        # drop trailing rows that are padding in every env of the batch: exact (they are masked
        # everywhere) and saves most of the attention cost when few humans are visible
        k = humans.shape[-2]
        used = valid.reshape(-1, k).any(0)
        k_eff = int(used.nonzero().max()) + 1 if bool(used.any()) else 1
        if k_eff < k:
            k = k_eff
            humans, valid = humans[..., :k, :], valid[..., :k]
            if c.variant != "height":
                extra = (extra[0][..., :k], *extra[1:])

        node = self.robot_node(robot, robot_velocity)
        if time_left is not None:
            node = torch.cat([node, time_left.to(node.dtype)], -1)
        r = self.robot_embed(node)  # [*B, Er]
        crowd = self._crowd(r, self.human_rows(humans, valid, extra), valid).reshape(*batch, c.human_out_dim)
        scan = (lidar / c.lidar_scale).reshape(-1, 1, lidar.shape[-1])
        lid = self.lidar_out(self.lidar_conv(scan).flatten(1)).reshape(*batch, c.lidar_out_dim)

        return torch.cat([self.robot_out(r), self.crowd_out(crowd), lid], -1)


    def _crowd(self, r: torch.Tensor, rows: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Human-human self-attention, then robot-human attention: ``r`` ``[*B, Er]``, ``rows``
        ``[*B, K, F]``, ``valid`` ``[*B, K]`` -> the crowd vector ``[M, Eo]`` (``M`` = prod(B)).

        Row-wise layers (embedding, the attention's projections, ``human_out``, ``key``) run on
        the valid rows alone, packed: padding rows only ever fed masked keys and discarded outputs,
        so leaving them out changes no output (the attention itself sees the padded ``[M, K]``
        layout, padding as zero keys behind the mask).
        """
        c = self.config
        k = rows.shape[-2]
        valid_flat = valid.reshape(-1, k)
        m, e, heads = valid_flat.shape[0], c.human_embed_dim, c.human_heads
        idx = valid_flat.reshape(-1).nonzero().squeeze(-1)  # [V] the valid rows of [M * K]

        def unpack(packed: torch.Tensor) -> torch.Tensor:  # [V, E] -> [M, K, E], zero on padding
            return packed.new_zeros(m * k, packed.shape[-1]).index_copy(0, idx, packed).view(m, k, -1)

        attn = self.human_attn
        h = self.human_embed(rows.reshape(m * k, -1).index_select(0, idx))  # [V, Eh]
        qkv = unpack(F.linear(h, attn.in_proj_weight, attn.in_proj_bias))  # [M, K, 3 Eh]
        q, key, value = qkv.view(m, k, 3, heads, e // heads).permute(2, 0, 3, 1, 4).unbind(0)  # [M, H, K, d]
        # an env without visible humans masks nothing (a finite softmax); its output is discarded
        pad = ~valid_flat & valid_flat.any(-1, keepdim=True)
        bias = torch.zeros(m, 1, 1, k, dtype=qkv.dtype, device=qkv.device).masked_fill(
            pad[:, None, None, :], float("-inf"))
        out = F.scaled_dot_product_attention(q, key, value, attn_mask=bias)  # [M, H, K, d]
        out = out.transpose(1, 2).reshape(m * k, e).index_select(0, idx)  # [V, Eh]
        h = self.human_out(F.linear(out, attn.out_proj.weight, attn.out_proj.bias))  # [V, Eo]
        keys = unpack(self.key(h))  # [M, K, Ea]
        h = unpack(h)  # [M, K, Eo]

        q = self.query(r).reshape(-1, 1, c.attn_dim)  # [M, 1, Ea]
        scores = (q * keys).sum(-1) / math.sqrt(c.attn_dim)  # [M, K]
        scores = scores.masked_fill(~valid_flat, torch.finfo(scores.dtype).min)
        weights = torch.softmax(scores, -1) * valid_flat  # exact zeros on padding / empty envs
        return (weights.unsqueeze(-1) * h).sum(-2)


def _orthogonal_mlp(mlp: nn.Module, hidden_gain: float, out_gain: float) -> nn.Module:
    linears = [m for m in mlp.modules() if isinstance(m, nn.Linear)]
    for i, layer in enumerate(linears):
        nn.init.orthogonal_(layer.weight, gain=out_gain if i == len(linears) - 1 else hidden_gain)
        nn.init.zeros_(layer.bias)
    return mlp


class HeightActorCritic(nn.Module):
    """HEIGHT actor-critic: a shared trunk (embedding + GRU) and actor / critic heads.

    Attributes:
        operator: :class:`torchrl.modules.ActorValueOperator` (the only registered child; its
            ``state_dict`` is the checkpoint of the network). Trunk, policy head and value head in one
            pass: the collection policy (writes ``action``, ``action_log_prob`` and ``state_value``).
        actor: ProbabilisticActor sequence (trunk + policy head) writing ``action`` and
            ``action_log_prob``; for ``ClipPPOLoss`` and evaluation.
        critic: value sequence (trunk + value head) writing ``state_value`` ``[*B, 1]``.
        value_head: the value head alone (reads ``("height", "features")``): the loss's critic
            when the actor has just written the features, so the trunk runs once per minibatch.
        gru: the :class:`torchrl.modules.GRUModule` (``make_primer()`` registers its state on the env).

    Args:
        config: :class:`HeightConfig`.
        action_spec: optional env action spec. Discrete: its ``n`` must equal ``config.num_actions``.
            Continuous: a ``Bounded`` spec whose bounds replace ``continuous_low/high``.
    """

    def __init__(self, config: HeightConfig, action_spec: TensorSpec | None = None):
        super().__init__()
        config.validate()
        self.config = config
        c = config
        embedding = HeightEmbedding(c)
        embed_module = TensorDictModule(embedding, in_keys=variant_in_keys(c.variant, c.time_input),
                                        out_keys=[EMBEDDING_KEY])
        gru = GRUModule(
            input_size=embedding.out_dim,
            hidden_size=c.gru_hidden,
            num_layers=c.gru_layers,
            in_keys=[EMBEDDING_KEY, RECURRENT_STATE_KEY, IS_INIT_KEY],
            out_keys=[FEATURES_KEY, ("next", RECURRENT_STATE_KEY)],
        )
        common = TensorDictSequential(embed_module, gru)

        if c.action_head == "discrete":
            spec = action_spec if action_spec is not None else CategoricalSpec(c.num_actions)
            n = getattr(spec, "n", None)
            if n is None and hasattr(spec, "space"):
                n = getattr(spec.space, "n", None)
            if n != c.num_actions:
                raise ValueError(f"policy.num_actions={c.num_actions} but the env's action spec has {n} actions")
            mlp = _orthogonal_mlp(
                MLP(in_features=c.gru_hidden, out_features=c.num_actions, num_cells=list(c.actor_cells),
                    activation_class=nn.Tanh), c.init_gain, c.actor_out_gain)
            head = TensorDictModule(mlp, in_keys=[FEATURES_KEY], out_keys=[LOGITS_KEY])
            policy = ProbabilisticActor(
                head, in_keys=[LOGITS_KEY], out_keys=[ACTION], spec=spec,
                distribution_class=CategoricalDist, return_log_prob=True)
        else:
            if action_spec is not None:
                low = action_spec.space.low.to(torch.float32)
                high = action_spec.space.high.to(torch.float32)
                spec = action_spec
            else:
                low = torch.tensor(c.continuous_low, dtype=torch.float32)
                high = torch.tensor(c.continuous_high, dtype=torch.float32)
                spec = Bounded(low=low, high=high, shape=low.shape)
            dim = low.shape[-1]
            mlp = _orthogonal_mlp(
                MLP(in_features=c.gru_hidden, out_features=2 * dim, num_cells=list(c.actor_cells),
                    activation_class=nn.Tanh), c.init_gain, c.actor_out_gain)
            head = TensorDictModule(nn.Sequential(mlp, NormalParamExtractor()), in_keys=[FEATURES_KEY],
                                    out_keys=[LOC_KEY, SCALE_KEY])
            policy = ProbabilisticActor(
                head, in_keys=[LOC_KEY, SCALE_KEY], out_keys=[ACTION], spec=spec,
                distribution_class=TanhNormal, distribution_kwargs={"low": low, "high": high},
                return_log_prob=True)
        value_mlp = _orthogonal_mlp(
            MLP(in_features=c.gru_hidden, out_features=1, num_cells=list(c.critic_cells),
                activation_class=nn.Tanh), c.init_gain, c.critic_out_gain)
        value = ValueOperator(value_mlp, in_keys=[FEATURES_KEY], out_keys=[STATE_VALUE_KEY])

        self.operator = ActorValueOperator(common, policy, value)
        # plain attributes (not registered twice in the state dict)
        self.__dict__["actor"] = self.operator.get_policy_operator()
        self.__dict__["critic"] = self.operator.get_value_operator()
        self.__dict__["value_head"] = value
        self.__dict__["gru"] = gru
        self.__dict__["embedding"] = embedding

    @property
    def in_keys(self) -> list:
        """Keys read from the env (observation keys, the recurrent state and ``is_init``)."""
        return list(self.actor.in_keys)

    def make_primer(self):
        """The :class:`torchrl.envs.TensorDictPrimer` for the GRU state (append it to the env)."""
        return self.gru.make_tensordict_primer()

    def signature(self) -> dict[str, Any]:
        """What a checkpoint must match to be loadable into this network."""
        return {"variant": self.config.variant, "style_dim": self.config.style_dim,
                "action_head": self.config.action_head, "config": self.config.to_dict()}


def make_height_actor_critic(config: HeightConfig | dict, action_spec: TensorSpec | None = None
                             ) -> HeightActorCritic:
    """Build the HEIGHT actor-critic of ``config`` (a :class:`HeightConfig` or a mapping of its fields)."""
    if not isinstance(config, HeightConfig):
        config = HeightConfig.from_dict(dict(config))
    return HeightActorCritic(config, action_spec)
