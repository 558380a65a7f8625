"""PRISM's online part as TorchRL transforms (paper, section 3).

:class:`TrajectoryHistory` -> :class:`StyleEncoder` (frozen encoder) -> :class:`StyleConfidence`,
built in that order by :func:`prism_transforms`. The transforms know only TensorDict keys (the
defaults are :mod:`prism_rl.keys`), so they compose onto any TorchRL env that exposes per-agent
positions ``[*B, A, 2]`` and a validity mask ``[*B, A]``.

What the outputs cover: with the default ``valid_key=("agents", "valid")`` every present human has
a history, an estimate ``("prism", "z")`` and a confidence, occluded ones included (the paper's
setting, and what the published results use): a policy that reads ``z`` per agent slot, rather than
gathering the visible rows through ``("observation", "human_slot")`` as
:class:`~prism_rl.models.height.HeightActorCritic` does, sees estimates of humans the robot cannot
see. ``valid_key=("agents", "observed")`` (:data:`prism_rl.keys.AGENTS_OBSERVED`: present and in the
robot's line of sight) is the perception-faithful choice: histories hold only the frames the robot
saw, so ``z`` and ``alpha`` come from what it perceived (pass ``velocity_key=None`` too for
velocities from observed frames alone).
"""

from __future__ import annotations

from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs.transforms import Compose, ExcludeTransform

from prism_rl.keys import (
    AGENTS_ID,
    AGENTS_POSITION,
    AGENTS_VALID,
    AGENTS_VELOCITY,
)
from prism_rl.transforms._common import BACKENDS
from prism_rl.transforms.confidence import StyleConfidence
from prism_rl.transforms.history import TrajectoryHistory
from prism_rl.transforms.style import StyleEncoder

__all__ = ["BACKENDS", "HISTORY_OUTPUTS", "StyleConfidence", "StyleEncoder", "TrajectoryHistory", "prism_transforms"]

#: ``prism_transforms(history_output=...)``: when ``("prism", "history")`` is computed.
HISTORY_OUTPUTS = ("every_step", "when_encoding")


def prism_transforms(
    encoder: nn.Module,
    *,
    T: int | None = None,
    every: int = 10,
    gate_radius: float = 2.5,
    beta: float = 0.1,
    gamma: float = 1.0,
    encoder_dtype=None,
    position_key: NestedKey = AGENTS_POSITION,
    velocity_key: NestedKey | None = AGENTS_VELOCITY,
    valid_key: NestedKey = AGENTS_VALID,
    id_key: NestedKey | None = AGENTS_ID,
    robot_index: int = 0,
    dt: float = 0.1,
    heading_key: NestedKey | None = None,
    heading_index: int | None = None,
    min_speed: float = 1e-3,
    reset_key: NestedKey | None = None,
    history_output: str = "every_step",
    backend: str = "auto",
) -> Compose:
    """``Compose(TrajectoryHistory, StyleEncoder, StyleConfidence)`` with consistent keys.

    Args:
        encoder: the frozen style encoder (see :class:`StyleEncoder`).
        T: history frames; default: ``encoder.T`` when the encoder has it, else 30. A ``T`` that
            disagrees with ``encoder.T`` is an error.
        every, gate_radius, encoder_dtype: :class:`StyleEncoder` schedule, gate and inference
            dtype.
        beta, gamma: :class:`StyleConfidence` smoothing and kernel width.
        position_key ... min_speed: :class:`TrajectoryHistory` inputs by role (defaults match
            :class:`prism_rl.envs.CrowdNavEnv`); ``robot_index`` is also the slot
            :class:`StyleEncoder` never takes as a target. ``valid_key``: ``("agents", "valid")``
            (default, every present human) or ``("agents", "observed")`` (the perception-faithful
            choice: only humans in the robot's line of sight; see the module docstring). Keys given
            as lists (a YAML ``prism.valid_key=[agents,observed]``) are read as tuples.
        reset_key: passed to all three (default: the env's reset keys).
        history_output: ``"every_step"`` (default): ``("prism", "history")`` holds every env's
            local-frame history at every step. ``"when_encoding"``: only the rows of the envs due
            for an encoder run this step are computed (the others are zero) and
            ``("prism", "history_written")`` ``[*B]`` marks them; ``z_raw``, ``fresh``, ``z``,
            ``alpha`` and the history mask are the same, bit for bit, at a fraction of the
            per-step cost (the history is what the transforms compute most of, and the policy
            never reads it). Training uses ``"when_encoding"`` (``conf/train.yaml``).
        backend: passed to all three: ``"auto"`` (default) runs their per-step bookkeeping as
            compiled CPU kernels when the state is a float32 / float64 CPU tensor, the torch code
            otherwise; ``"torch"`` or ``"numba"`` forces one (``BACKENDS``). Outputs agree to
            float rounding; the encoder always runs in torch.

    Outputs use the :mod:`prism_rl.keys` ``PRISM_*`` keys.

    Examples:
        >>> from prism_rl.models import PrismEncoder
        >>> t = prism_transforms(PrismEncoder(d_model=32, heads=2), every=10)
        >>> [type(x).__name__ for x in t]
        ['TrajectoryHistory', 'StyleEncoder', 'StyleConfidence']
        >>> t[0].T
        30
    """
    position_key, velocity_key, valid_key, id_key, heading_key, reset_key = (
        tuple(k) if isinstance(k, list) else k
        for k in (position_key, velocity_key, valid_key, id_key, heading_key, reset_key))
    encoder_t = getattr(encoder, "T", None)
    if T is None:
        T = encoder_t if isinstance(encoder_t, int) and not isinstance(encoder_t, bool) else 30
    elif isinstance(encoder_t, int) and encoder_t != T:
        raise ValueError(f"prism_transforms: T={T!r} disagrees with the encoder's T={encoder_t}")
    if history_output not in HISTORY_OUTPUTS:
        raise ValueError(
            f"prism_transforms: history_output={history_output!r} unknown; allowed: {', '.join(HISTORY_OUTPUTS)}")
    history = TrajectoryHistory(
        T,
        position_key=position_key,
        velocity_key=velocity_key,
        valid_key=valid_key,
        id_key=id_key,
        robot_index=robot_index,
        dt=dt,
        heading_key=heading_key,
        heading_index=heading_index,
        min_speed=min_speed,
        reset_key=reset_key,
        encode_every=every if history_output == "when_encoding" else None,
        backend=backend,
    )
    style = StyleEncoder(encoder, every=every, gate_radius=gate_radius, robot_index=robot_index,
                         encoder_dtype=encoder_dtype, reset_key=reset_key, backend=backend)
    confidence = StyleConfidence(beta=beta, gamma=gamma, reset_key=reset_key, backend=backend)
    if history_output == "when_encoding":
        # the history (and which rows hold one) passes from TrajectoryHistory to StyleEncoder only
        return Compose(history, style, confidence, ExcludeTransform(history.history_key, history.written_key))
    return Compose(history, style, confidence)
