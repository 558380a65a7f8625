"""Edits of per-agent observation entries, as TensorDict transforms.

- :class:`InputEdit`: the base, a stateless-in-spec edit applied on every reset and step;
- :class:`ShuffleAgentRows`: per-agent entries ``[*B, A]`` or ``[*B, A, D]`` permuted among the present
  humans of each env, one permutation per episode for all of them: the control ``policy.input_control=shuffled``
  (each ground-truth or style input attached to another human) and, for z, the closed-loop ablation
  ``z_shuffled`` (:mod:`prism_rl.eval.ablations`).

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from prism_rl import keys
    >>> td = TensorDict({keys.AGENTS_STIFFNESS: torch.tensor([[0.0, 1.0, 2.0, 3.0]]),
    ...                  keys.AGENTS_VALID: torch.ones(1, 4, dtype=torch.bool),
    ...                  keys.AGENTS_ID: torch.arange(4)[None]}, batch_size=[1])
    >>> out = ShuffleAgentRows([keys.AGENTS_STIFFNESS], seed=0)(td.clone())[keys.AGENTS_STIFFNESS]
    >>> out[0, 0].item(), sorted(out[0, 1:].tolist()) == [1.0, 2.0, 3.0]  # the robot keeps its row
    (0.0, True)
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.envs.transforms import Transform

from prism_rl import keys

__all__ = ["InputEdit", "ShuffleAgentRows"]


class InputEdit(Transform):
    """An edit of observation entries on every reset and step (specs unchanged); ``hint`` says where
    to append it when an entry it edits is missing."""

    hint = "append this transform after the transforms (or the env) that write it"

    def __init__(self, in_keys: list[NestedKey]):
        keys_ = [unravel_key(k) for k in in_keys]
        super().__init__(in_keys=keys_, out_keys=keys_)

    def _edit(self, td: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError

    def _check(self, td: TensorDictBase) -> None:
        for key in self.in_keys:
            if td.get(key, None) is None:
                raise KeyError(f"{type(self).__name__}: {key} not found; {self.hint}")

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        self._check(next_tensordict)
        return self._edit(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)


class ShuffleAgentRows(InputEdit):
    """Permute per-agent entries ``[*B, A]`` or ``[*B, A, D]`` across the present humans of each env.

    Per env, one uniformly random permutation of its valid non-robot slots (``("agents", "valid")``
    ``[*B, A]``) is drawn when an episode starts (detected as a change of ``("agents", "id")``
    ``[*B, A]``, new for every episode) and applied at every step of it to every entry of ``entries``
    alike; the robot slot and absent slots keep their own rows. A random permutation may leave some
    humans in place (with one human, none moves). Draws come from a generator seeded with ``seed``.
    """

    def __init__(self, entries: Sequence[NestedKey], seed: int = 0, valid_key: NestedKey = keys.AGENTS_VALID,
                 id_key: NestedKey = keys.AGENTS_ID, robot_index: int = 0):
        if isinstance(entries, str) or not len(entries):
            raise ValueError(f"ShuffleAgentRows: entries must be a non-empty list of keys, got {entries!r}")
        super().__init__([*entries, valid_key, id_key])
        *self.entries, self.valid_key, self.id_key = self.in_keys
        self.out_keys = list(self.entries)
        self.robot_index = int(robot_index)
        self.generator = torch.Generator().manual_seed(int(seed))
        self._sort_keys: torch.Tensor | None = None
        self._ids: torch.Tensor | None = None

    def _source(self, valid: torch.Tensor, ids: torch.Tensor) -> torch.Tensor:
        """``[*B, A]``: the slot each slot's row comes from in this step (the episode's permutation)."""
        ids_cpu = ids.detach().cpu()
        if self._ids is None or self._ids.shape != ids_cpu.shape:
            new = torch.ones(ids_cpu.shape[:-1], dtype=torch.bool)
            self._sort_keys = torch.empty(ids_cpu.shape, dtype=torch.float64)
        else:
            new = (ids_cpu != self._ids).any(-1)
        if new.any():
            self._sort_keys[new] = torch.rand((int(new.sum()), ids_cpu.shape[-1]), generator=self.generator,
                                              dtype=torch.float64)
        self._ids = ids_cpu.clone()
        movable = valid.detach().cpu().clone()
        movable[..., self.robot_index] = False
        slots = torch.arange(movable.shape[-1], dtype=torch.float64).expand(movable.shape)
        inf = torch.tensor(float("inf"), dtype=torch.float64)
        # movable slots first (ascending index, resp. in random order), the others after, in index order
        dest = torch.argsort(torch.where(movable, slots, inf), dim=-1, stable=True)
        src = torch.argsort(torch.where(movable, self._sort_keys, inf), dim=-1, stable=True)
        return torch.empty_like(dest).scatter_(-1, dest, src)

    def _edit(self, td):
        valid, ids = td.get(self.valid_key).to(torch.bool), td.get(self.id_key)
        xs = [td.get(key) for key in self.entries]
        for key, x in zip(self.entries, xs):
            if x.shape[: valid.dim()] != valid.shape or x.dim() > valid.dim() + 1 or ids.shape != valid.shape:
                raise ValueError(f"{type(self).__name__}: {key} {list(x.shape)} must be [*B, A] or [*B, A, D] with "
                                 f"valid and id [*B, A], got valid {list(valid.shape)}, id {list(ids.shape)}")
        source = self._source(valid, ids)
        for key, x in zip(self.entries, xs):
            index = source.to(x.device)
            td.set(key, x.gather(-1, index) if x.dim() == valid.dim()
                   else x.gather(-2, index[..., None].expand_as(x)))
        return td
