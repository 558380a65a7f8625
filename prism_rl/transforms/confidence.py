"""``StyleConfidence``: EWMA-smoothed style vectors and their RBF confidence ``alpha``."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import Bounded, Composite, Unbounded

from prism_rl.keys import PRISM_ALPHA, PRISM_FRESH, PRISM_HISTORY_MASK, PRISM_Z, PRISM_Z_RAW
from prism_rl.transforms._common import StatefulTransform, check_positive, format_key
from prism_rl.transforms._kernels import confidence_step

__all__ = ["StyleConfidence"]


class StyleConfidence(StatefulTransform):
    """Smoothed style ``z`` and confidence ``alpha`` per target (paper, section 3.3).

    Reads ``z_raw_key`` ``[*B, A, D]`` and ``fresh_key`` ``[*B, A]`` (what
    :class:`~prism_rl.transforms.StyleEncoder` writes) and, when ``mask_key`` is not None,
    the history mask ``[*B, A, T]``. Writes ``z_key`` ``[*B, A, D]`` and ``alpha_key``
    ``[*B, A]`` in ``[0, 1]``.

    On each fresh estimate ``zhat`` of a target (``fresh`` True)::

        sigma2 <- (1 - beta) * sigma2 + beta * ||zhat - z||^2
        z      <- (1 - beta) * z + beta * zhat
        alpha   = exp(-sigma2 / (2 * gamma^2))

    Before a target's first fresh estimate ``z = 0``, ``sigma2 = 0`` and ``alpha = 0``; the first
    estimate is applied to ``z = 0`` with the same formulas. Between fresh estimates ``z`` and
    ``alpha`` are held. A target's state restarts (``z = 0``, ``alpha = 0``) when its env resets
    and, with ``mask_key``, whenever its history holds fewer than ``T`` valid frames (a new agent
    in the slot; this matches :class:`StyleEncoder`'s ``z_raw = 0`` rule).

    Args:
        beta: smoothing factor, in ``(0, 1]``.
        gamma: RBF kernel width, ``> 0``.
        z_raw_key, fresh_key, mask_key: inputs (``mask_key=None``: only resets restart a target).
        z_key, alpha_key: outputs.
        reset_key: the reset entry to read; default: the parent env's reset keys.
        backend: ``"auto"``, ``"torch"`` or ``"numba"``, as :class:`TrajectoryHistory`'s.

    Examples:
        >>> import math
        >>> conf = StyleConfidence(beta=0.1, gamma=1.0)
        >>> # a first fresh estimate zhat with ||zhat||^2 = 4 gives sigma2 = 0.4
        >>> round(math.exp(-0.1 * 4.0 / (2 * 1.0 ** 2)), 4)
        0.8187
    """

    _state_names = ("_z", "_sigma2", "_alpha", "_seen")
    _float_state = "_z"

    def __init__(
        self,
        beta: float = 0.1,
        gamma: float = 1.0,
        *,
        z_raw_key: NestedKey = PRISM_Z_RAW,
        fresh_key: NestedKey = PRISM_FRESH,
        mask_key: NestedKey | None = PRISM_HISTORY_MASK,
        z_key: NestedKey = PRISM_Z,
        alpha_key: NestedKey = PRISM_ALPHA,
        reset_key: NestedKey | None = None,
        backend: str = "auto",
    ):
        owner = type(self).__name__
        try:
            beta_value = float(beta)
        except (TypeError, ValueError):
            raise ValueError(f"{owner}: beta must be a number in (0, 1], got {beta!r}") from None
        if not 0.0 < beta_value <= 1.0:
            raise ValueError(f"{owner}: beta must be in (0, 1], got {beta!r}")
        self.beta = beta_value
        self.gamma = check_positive(owner, "gamma", gamma)
        self.z_raw_key = unravel_key(z_raw_key)
        self.fresh_key = unravel_key(fresh_key)
        self.mask_key = None if mask_key is None else unravel_key(mask_key)
        self.z_key = unravel_key(z_key)
        self.alpha_key = unravel_key(alpha_key)
        super().__init__(list(self._roles().values()), [self.z_key, self.alpha_key], reset_key,
                         backend)

    def _roles(self) -> dict[str, NestedKey]:
        roles = {"z_raw_key": self.z_raw_key, "fresh_key": self.fresh_key}
        if self.mask_key is not None:
            roles["mask_key"] = self.mask_key
        return roles

    def _read(self, data: TensorDictBase):
        owner = type(self).__name__
        z_raw = self._get(data, "z_raw_key")
        fresh = self._get(data, "fresh_key")
        if z_raw.ndim < 2:
            raise ValueError(
                f"{owner}: z_raw_key={format_key(self.z_raw_key)} must have shape [*, A, D], "
                f"got {list(z_raw.shape)}"
            )
        if fresh.shape != z_raw.shape[:-1]:
            raise ValueError(
                f"{owner}: fresh_key={format_key(self.fresh_key)} must have shape "
                f"{list(z_raw.shape[:-1])} (z_raw's [*, A]), got {list(fresh.shape)}"
            )
        mask = None
        if self.mask_key is not None:
            mask = self._get(data, "mask_key")
            if mask.shape[:-1] != z_raw.shape[:-1]:
                raise ValueError(
                    f"{owner}: mask_key={format_key(self.mask_key)} must have shape "
                    f"{list(z_raw.shape[:-1])} + [T], got {list(mask.shape)}"
                )
        return z_raw, fresh.to(torch.bool), mask

    def _batch_of(self, data: TensorDictBase) -> torch.Size:
        z_raw = self._get(data, "z_raw_key")
        if z_raw.ndim < 2:
            self._read(data)  # raises the shape error
        return z_raw.shape[:-2]

    def _allocate(self, data: TensorDictBase) -> None:
        z_raw = self._get(data, "z_raw_key")
        self._z = torch.zeros_like(z_raw)
        self._sigma2 = torch.zeros(z_raw.shape[:-1], dtype=z_raw.dtype, device=z_raw.device)
        self._alpha = torch.zeros_like(self._sigma2)
        self._seen = torch.zeros(z_raw.shape[:-1], dtype=torch.bool, device=z_raw.device)

    def _clear(self, mask: torch.Tensor) -> None:
        self._forget(mask[..., None].expand(self._seen.shape))

    def _forget(self, targets: torch.Tensor) -> None:
        """Restart the targets flagged by ``targets`` ``[*B, A]``. (State is updated in place: it is
        never handed out, the outputs are copies.)"""
        self._z.masked_fill_(targets[..., None], 0.0)
        self._sigma2.masked_fill_(targets, 0.0)
        self._alpha.masked_fill_(targets, 0.0)
        self._seen &= ~targets

    def _update(self, data: TensorDictBase, reset_mask: torch.Tensor | None) -> TensorDictBase:
        z_raw, fresh, mask = self._read(data)
        if z_raw.shape != self._z.shape:
            raise ValueError(
                f"{type(self).__name__}: z_raw_key={format_key(self.z_raw_key)} has shape "
                f"{list(z_raw.shape)}, the state holds {list(self._z.shape)}"
            )
        if self._kernels():
            st = self._state_numpy()
            n = st["_seen"].shape[0]
            confidence_step(
                st["_z"], st["_sigma2"], st["_alpha"], st["_seen"], self._rows(z_raw, self._z.dtype),
                self._rows(fresh), np.zeros((1, 1, 1), np.bool_) if mask is None else self._rows(mask, torch.bool),
                mask is not None, np.zeros(n, np.bool_) if reset_mask is None else self._rows(reset_mask),
                reset_mask is not None, self.beta, 2.0 * self.gamma**2)
            z, alpha = self._output(st["_z"].copy()), self._output(st["_alpha"].copy())
        else:
            self._update_torch(z_raw, fresh, mask, reset_mask)
            z, alpha = self._z.clone(), self._alpha.clone()
        data.set(self.z_key, z)  # held across steps: hand out copies
        data.set(self.alpha_key, alpha)
        return data

    def _update_torch(self, z_raw, fresh, mask, reset_mask) -> None:
        if mask is not None and bool(self._seen.any()):
            stale = self._seen & (mask.sum(-1) != mask.shape[-1])  # fewer than T valid frames
            if bool(stale.any()):
                self._forget(stale)
        if reset_mask is not None:
            fresh = fresh & reset_mask[..., None]
        run = fresh.any(-1)
        if bool(run.any()):
            self._ewma(z_raw[run], fresh[run], run)

    def _ewma(self, zhat: torch.Tensor, fresh: torch.Tensor, run: torch.Tensor) -> None:
        """The paper's updates for the envs flagged by ``run`` (``zhat`` ``[M, A, D]``)."""
        beta = self.beta
        z, sigma2 = self._z[run], self._sigma2[run]
        sigma2_new = torch.where(fresh, (1.0 - beta) * sigma2 + beta * (zhat - z).pow(2).sum(-1), sigma2)
        seen = self._seen[run] | fresh
        self._z[run] = torch.where(fresh[..., None], (1.0 - beta) * z + beta * zhat, z)
        self._sigma2[run] = sigma2_new
        self._alpha[run] = torch.exp(-sigma2_new / (2.0 * self.gamma**2)) * seen
        self._seen[run] = seen

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        owner = type(self).__name__
        self._check_reset_key()
        z_spec = self._observation_leaf(observation_spec, "z_raw_key")
        fresh_spec = self._observation_leaf(observation_spec, "fresh_key")
        if len(z_spec.shape) < 2:
            raise ValueError(
                f"{owner}: z_raw_key={format_key(self.z_raw_key)} must have shape [*, A, D] in "
                f"the observation spec, got {list(z_spec.shape)}"
            )
        if fresh_spec.shape != z_spec.shape[:-1]:
            raise ValueError(
                f"{owner}: fresh_key={format_key(self.fresh_key)} must have shape "
                f"{list(z_spec.shape[:-1])} in the observation spec, got {list(fresh_spec.shape)}"
            )
        if self.mask_key is not None:
            self._observation_leaf(observation_spec, "mask_key")
        observation_spec[self.z_key] = Unbounded(
            shape=z_spec.shape, dtype=z_spec.dtype, device=z_spec.device
        )
        observation_spec[self.alpha_key] = Bounded(
            low=0.0, high=1.0, shape=z_spec.shape[:-1], dtype=z_spec.dtype, device=z_spec.device
        )
        return observation_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}(beta={self.beta}, gamma={self.gamma})"
