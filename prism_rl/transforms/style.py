"""``StyleEncoder``: runs a frozen PRISM encoder on the trajectory histories on a fixed schedule."""

from __future__ import annotations

import copy
import inspect

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.data import Binary, Composite, Unbounded

from prism_rl.keys import PRISM_FRESH, PRISM_HISTORY, PRISM_HISTORY_MASK, PRISM_HISTORY_WRITTEN, PRISM_Z_RAW
from prism_rl.transforms._common import StatefulTransform, check_positive, encoder_due, format_key, numpy_view
from prism_rl.transforms._kernels import style_fresh, style_schedule, style_store

__all__ = ["StyleEncoder"]


class StyleEncoder(StatefulTransform):
    """Raw Interaction Style Vectors from a frozen encoder, every ``every`` control steps.

    Reads ``history_key`` ``[*B, A, T, 4]`` and ``mask_key`` ``[*B, A, T]`` (what
    :class:`~prism_rl.transforms.TrajectoryHistory` writes) and writes ``z_raw_key``
    ``[*B, A, D]`` and ``fresh_key`` ``[*B, A]`` bool, where ``D = encoder.out_dim``.

    Schedule (per env, reset-aware): with ``k`` the number of steps since the env's last reset
    (``k = 0`` on the reset frame, so ``k + 1`` frames exist), the encoder runs at the steps where
    ``k >= T - 1`` and ``(k - (T - 1)) % every == 0``: the first time once ``T`` frames exist,
    then every ``every`` steps. All envs due at a step go through one batched ``encoder(history,
    mask)`` call, in ``eval()`` mode and under ``torch.no_grad()``; an encoder whose ``forward``
    takes a ``targets`` keyword (as :class:`~prism_rl.models.PrismEncoder` does) also gets the
    ``[M, A]`` mask of the slots that take a new estimate, so it computes only those.

    Targets are the slots other than ``robot_index`` (the robot is context only, as in the
    paper; its ``z_raw`` stays 0). Per target, at a step where its env is due, a new estimate is
    taken (``fresh = True``, ``z_raw`` replaced) when

    - its history holds ``T`` valid frames (a full window), and
    - some other agent that is valid at the current frame (the robot included) is within
      ``gate_radius`` metres of it at the current frame (the gate).

    A target that fails the gate keeps its previous ``z_raw``. A target whose history holds fewer
    than ``T`` valid frames (new in its slot, absent, or just reset) has ``z_raw = 0``, at every
    step. Between due steps ``z_raw`` is held and ``fresh`` is False.

    Args:
        encoder: a frozen ``nn.Module`` with the :class:`~prism_rl.models.PrismEncoder` call
            signature (``[*, A, T, 4]``, ``[*, A, T]`` -> ``[*, A, D]``) and an ``out_dim``
            attribute; it is put (and kept) in ``eval()`` mode, its weights are not touched.
        every: control steps between encoder runs (>= 1).
        gate_radius: metres (> 0; ``float("inf")`` disables the gate).
        robot_index: the robot's slot, never a target (``None``: every slot is a target).
        encoder_dtype: run a private copy of the encoder cast to this dtype (``None``: as given).
            ``torch.bfloat16`` about doubles :class:`~prism_rl.models.PrismEncoder`'s CPU
            throughput on CPUs with AMX / AVX-512-BF16, for a relative error of ``z`` of about
            0.5% (below 1% in our checks of untrained encoders; check a trained one before
            relying on it). ``z_raw`` keeps the history's dtype.
        history_key, mask_key: inputs; z_raw_key, fresh_key: outputs.
        reset_key: the reset entry to read; default: the parent env's reset keys.
        written_key: optional input: ``[*B]`` bool, the envs whose history rows were written this
            step (``TrajectoryHistory(encode_every=...)`` writes only the envs due here); when
            present, an env due here without written rows is an error (the two schedules differ).
        backend: ``"auto"``, ``"torch"`` or ``"numba"``, as :class:`TrajectoryHistory`'s (the
            schedule, gate and bookkeeping; the encoder itself always runs in torch).

    Examples:
        >>> import torch
        >>> from prism_rl.models import PrismEncoder
        >>> from prism_rl.transforms import StyleEncoder
        >>> style = StyleEncoder(PrismEncoder(d_model=32, heads=2, T=30), every=10)
        >>> style.out_dim, style.every, style.gate_radius
        (128, 10, 2.5)
    """

    _state_names = ("_z_raw", "_has", "_steps")
    _float_state = "_z_raw"

    def __init__(
        self,
        encoder: nn.Module,
        every: int = 10,
        gate_radius: float = 2.5,
        *,
        robot_index: int | None = 0,
        encoder_dtype: torch.dtype | None = None,
        history_key: NestedKey = PRISM_HISTORY,
        mask_key: NestedKey = PRISM_HISTORY_MASK,
        z_raw_key: NestedKey = PRISM_Z_RAW,
        fresh_key: NestedKey = PRISM_FRESH,
        reset_key: NestedKey | None = None,
        written_key: NestedKey = PRISM_HISTORY_WRITTEN,
        backend: str = "auto",
    ):
        owner = type(self).__name__
        if not isinstance(encoder, nn.Module):
            raise TypeError(f"{owner}: encoder must be an nn.Module, got {type(encoder).__name__}")
        out_dim = getattr(encoder, "out_dim", None)
        if isinstance(out_dim, bool) or not isinstance(out_dim, int) or out_dim < 1:
            raise ValueError(
                f"{owner}: encoder must have an int attribute out_dim >= 1 (the size D of z), "
                f"got {out_dim!r}"
            )
        if robot_index is not None and (isinstance(robot_index, bool) or not isinstance(robot_index, int)):
            raise ValueError(f"{owner}: robot_index must be an int slot index or None, got {robot_index!r}")
        self.robot_index = robot_index
        self.every = check_positive(owner, "every", every, integer=True)
        self.gate_radius = check_positive(owner, "gate_radius", gate_radius, allow_inf=True)
        self.out_dim = out_dim
        self.history_key = unravel_key(history_key)
        self.mask_key = unravel_key(mask_key)
        self.z_raw_key = unravel_key(z_raw_key)
        self.fresh_key = unravel_key(fresh_key)
        self.written_key = unravel_key(written_key)
        super().__init__([self.history_key, self.mask_key], [self.z_raw_key, self.fresh_key], reset_key,
                         backend)
        if encoder_dtype is not None:
            if not isinstance(encoder_dtype, torch.dtype) or not encoder_dtype.is_floating_point:
                raise ValueError(
                    f"{owner}: encoder_dtype must be a floating torch.dtype (e.g. torch.bfloat16) "
                    f"or None, got {encoder_dtype!r}"
                )
            encoder = copy.deepcopy(encoder).to(encoder_dtype)  # the caller's module is untouched
        self.encoder_dtype = encoder_dtype
        self.encoder = encoder
        self.encoder.eval()
        try:
            params = inspect.signature(encoder.forward).parameters
        except (TypeError, ValueError):
            params = {}
        self._pass_targets = "targets" in params
        self._history_dtype = torch.get_default_dtype()  # z_raw's dtype until a history or spec tells

    def train(self, mode: bool = True) -> StyleEncoder:
        """Switches the transform's mode; the encoder itself always stays in ``eval()`` mode."""
        super().train(mode)
        self.encoder.eval()
        return self

    def _roles(self) -> dict[str, NestedKey]:
        return {"history_key": self.history_key, "mask_key": self.mask_key}

    def _read(self, data: TensorDictBase) -> tuple[torch.Tensor | None, torch.Tensor]:
        """``(history, mask)``; the history may be absent (``None``) on steps where no env is due
        (``TrajectoryHistory(encode_every=...)`` writes it only then)."""
        mask = self._get(data, "mask_key")
        history = data.get(self.history_key, None)
        if history is None:
            if mask.ndim < 2:
                raise ValueError(
                    f"{type(self).__name__}: mask_key={format_key(self.mask_key)} must have shape "
                    f"[*, A, T], got {list(mask.shape)}"
                )
            return None, mask.to(torch.bool)
        if history.ndim < 3 or history.shape[-1] != 4:
            raise ValueError(
                f"{type(self).__name__}: history_key={format_key(self.history_key)} must have "
                f"shape [*, A, T, 4], got {list(history.shape)}"
            )
        if mask.shape != history.shape[:-1]:
            raise ValueError(
                f"{type(self).__name__}: mask_key={format_key(self.mask_key)} must have shape "
                f"{list(history.shape[:-1])} (history's [*, A, T]), got {list(mask.shape)}"
            )
        return history, mask.to(torch.bool)

    def _batch_of(self, data: TensorDictBase) -> torch.Size:
        if data.get(self.history_key, None) is None and data.get(self.mask_key, None) is None:
            self._get(data, "history_key")  # raises the missing-key error
        history, mask = self._read(data)
        return mask.shape[:-2]

    def _allocate(self, data: TensorDictBase) -> None:
        history, mask = self._read(data)
        *batch, a, _ = mask.shape
        dtype = history.dtype if history is not None else self._history_dtype
        self._z_raw = torch.zeros(*batch, a, self.out_dim, dtype=dtype, device=mask.device)
        self._has = torch.zeros(*batch, a, dtype=torch.bool, device=mask.device)  # z_raw != 0
        # steps since the reset: -1 until the first frame (a reset frame or a first step) makes it 0
        self._steps = torch.full(batch, -1, dtype=torch.int64, device=mask.device)

    def _clear(self, mask: torch.Tensor) -> None:
        # state is updated in place: it is never handed out (the outputs are copies)
        self._z_raw.masked_fill_(mask[..., None, None], 0.0)
        self._has.masked_fill_(mask[..., None], False)
        self._steps.masked_fill_(mask, -1)  # the reset frame below makes it 0

    def _robot_slot(self, num_agents: int) -> int:
        if not -num_agents <= self.robot_index < num_agents:
            raise ValueError(
                f"{type(self).__name__}: robot_index={self.robot_index} is out of range for "
                f"{num_agents} agent slots (allowed: {-num_agents}..{num_agents - 1}, or None)"
            )
        return self.robot_index % num_agents

    def gate(self, history: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """``[*B, A]`` bool: another agent valid now is within ``gate_radius`` of the target.

        ``history`` ``[*B, A, T, 4]``, ``mask`` ``[*B, A, T]``; the current frame is ``T - 1``
        (distances do not depend on the local frame).
        """
        now = history[..., -1, :2]
        here = mask[..., -1]
        dist = torch.linalg.vector_norm(now[..., :, None, :] - now[..., None, :, :], dim=-1)
        a = now.shape[-2]
        eye = torch.eye(a, dtype=torch.bool, device=now.device)
        near = (dist <= self.gate_radius) & here[..., None, :] & here[..., :, None] & ~eye
        return near.any(-1)

    def _update(self, data: TensorDictBase, reset_mask: torch.Tensor | None) -> TensorDictBase:
        history, mask = self._read(data)
        t = mask.shape[-1]
        if mask.shape[-2] != self._z_raw.shape[-2]:
            key = self.history_key if history is not None else self.mask_key
            raise ValueError(
                f"{type(self).__name__}: {'history_key' if history is not None else 'mask_key'}="
                f"{format_key(key)} has {mask.shape[-2]} agent slots, the state holds {self._z_raw.shape[-2]}"
            )
        if self._kernels():
            return self._update_kernels(data, reset_mask, history, mask)
        self._steps += 1 if reset_mask is None else reset_mask  # a reset call advances only the reset envs
        due = encoder_due(self._steps, t, self.every)
        if reset_mask is not None:
            due = due & reset_mask
        fresh = torch.zeros(self._has.shape, dtype=torch.bool, device=self._has.device)
        if bool(self._has.any()):
            stale = self._has & (mask.sum(-1) != t)  # held estimates of targets that lost their full window
            if bool(stale.any()):
                self._z_raw.masked_fill_(stale[..., None], 0.0)
                self._has &= ~stale
        if bool(due.any()):
            self._require_history(history, t)
            self._check_written(data, due, t)
            # the due envs only: a full window (T valid frames) and someone within gate_radius
            h, m = history[due], mask[due]
            fresh_due = (m.sum(-1) == t) & self.gate(h, m)
            if self.robot_index is not None:
                fresh_due[..., self._robot_slot(fresh_due.shape[-1])] = False
            if bool(fresh_due.any()):
                fresh[due] = fresh_due
                self._estimate(history, mask, fresh, fresh.any(-1))
        data.set(self.z_raw_key, self._z_raw.clone())  # held across steps: hand out copies
        data.set(self.fresh_key, fresh)
        return data

    def _update_kernels(self, data, reset_mask, history, mask) -> TensorDictBase:
        """:meth:`_update` with the schedule, the gate and the store compiled
        (:mod:`prism_rl.transforms._kernels`); the encoder call is the same."""
        st = self._state_numpy()
        n, a, _ = st["_z_raw"].shape
        t = mask.shape[-1]
        mask_np = self._rows(mask)
        due = np.empty(n, dtype=np.bool_)
        n_due = style_schedule(st["_steps"], st["_has"], st["_z_raw"], mask_np,
                               np.zeros(n, np.bool_) if reset_mask is None else self._rows(reset_mask),
                               reset_mask is not None, self.every, due)
        fresh = np.zeros((n, a), dtype=np.bool_)
        if n_due:
            self._require_history(history, t)
            self._check_written(data, due, t)
            robot = -1 if self.robot_index is None else self._robot_slot(a)
            history_np = self._rows(history, self._z_raw.dtype)
            if style_fresh(history_np, mask_np, due, robot, self.gate_radius, fresh):
                run = fresh.any(-1)
                estimate = self._encode(torch.from_numpy(history_np[run]), torch.from_numpy(mask_np[run]),
                                        torch.from_numpy(fresh[run]))
                style_store(st["_z_raw"], st["_has"], fresh, run,
                            np.ascontiguousarray(numpy_view(estimate.to(self._z_raw.dtype))))
        data.set(self.z_raw_key, self._output(st["_z_raw"].copy()))  # held across steps: hand out copies
        data.set(self.fresh_key, self._output(fresh))
        return data

    def _require_history(self, history, t: int) -> None:
        if history is None:
            raise KeyError(
                f"{type(self).__name__}: history_key={format_key(self.history_key)} not found at a "
                f"step where envs are due for an encoder run (every={self.every}, T={t}); a "
                "TrajectoryHistory(encode_every=...) writes it only when its own schedule is due: "
                "encode_every must equal StyleEncoder(every=...), with the same T"
            )

    def _check_written(self, data: TensorDictBase, due, t: int) -> None:
        """With a history written only for due envs (``TrajectoryHistory(encode_every=...)``), every
        env due here must have its rows written (``due``: ``[*B]`` tensor, or ``[N]`` numpy on the
        kernel path)."""
        written = data.get(self.written_key, None)
        if written is None:
            return
        if isinstance(due, np.ndarray):
            ok = (self._rows(written, torch.bool) | ~due).all()
        else:
            ok = bool((written.to(torch.bool) | ~due).all())
        if not ok:
            raise ValueError(
                f"{type(self).__name__}: envs due for an encoder run (every={self.every}, "
                f"T={t}) have no history this step ({format_key(self.written_key)} is False for them): "
                "TrajectoryHistory(encode_every=...) must equal StyleEncoder(every=...) with the same T"
            )

    def _estimate(self, history, mask, fresh, run) -> None:
        """One batched encoder call over the envs flagged by ``run`` ``[*B]``; store its estimates."""
        estimate = self._encode(history[run], mask[run], fresh[run])
        self._z_raw[run] = torch.where(fresh[run][..., None], estimate.to(self._z_raw.dtype), self._z_raw[run])
        self._has |= fresh

    def _encode(self, history, mask, targets) -> torch.Tensor:
        """``[M, A, D]``: the encoder on the rows of the ``M`` envs that run (``history``
        ``[M, A, T, 4]``, ``mask`` ``[M, A, T]``; ``targets`` ``[M, A]`` the slots that take a new
        estimate)."""
        with torch.no_grad():
            if self._pass_targets:
                estimate = self.encoder(history, mask, targets=targets)
            else:
                estimate = self.encoder(history, mask)
        expected = (history.shape[0], history.shape[-3], self.out_dim)
        if tuple(estimate.shape) != expected:
            raise ValueError(
                f"{type(self).__name__}: encoder returned shape {list(estimate.shape)}, expected "
                f"[M, A, out_dim={self.out_dim}] = {list(expected)} for input {list(history.shape)}"
            )
        return estimate

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        owner = type(self).__name__
        self._check_reset_key()
        history_spec = self._observation_leaf(observation_spec, "history_key")
        mask_spec = self._observation_leaf(observation_spec, "mask_key")
        shape = history_spec.shape
        if len(shape) < 3 or shape[-1] != 4:
            raise ValueError(
                f"{owner}: history_key={format_key(self.history_key)} must have shape "
                f"[*, A, T, 4] in the observation spec, got {list(shape)}"
            )
        if mask_spec.shape != shape[:-1]:
            raise ValueError(
                f"{owner}: mask_key={format_key(self.mask_key)} must have shape "
                f"{list(shape[:-1])} in the observation spec, got {list(mask_spec.shape)}"
            )
        agents = shape[:-2]
        self._history_dtype = history_spec.dtype
        if self.robot_index is not None:
            self._robot_slot(agents[-1])
        observation_spec[self.z_raw_key] = Unbounded(
            shape=agents + (self.out_dim,), dtype=history_spec.dtype, device=history_spec.device
        )
        observation_spec[self.fresh_key] = Binary(
            shape=agents, dtype=torch.bool, device=history_spec.device
        )
        return observation_spec

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(encoder={type(self.encoder).__name__}, out_dim={self.out_dim}, "
            f"every={self.every}, gate_radius={self.gate_radius}, robot_index={self.robot_index})"
        )
