"""Closed-loop ablations of PRISM's policy inputs, as TensorDict transforms.

Appended to the env *after* the PRISM transforms, they edit only what the policy reads,
``("prism", "z")`` ``[*B, A, D]`` and ``("prism", "alpha")`` ``[*B, A]``; the PRISM transforms keep
their own state in buffers, so their smoothing and confidence evolve exactly as without the
ablation. The same trained checkpoint is evaluated with and without each one:

- :class:`ConstantAlpha` (``alpha_removed``): alpha := ``value`` (0: the input is removed, a zero
  input contributing nothing through the first linear layer);
- :class:`ConstantZ` (``z_zeroed``): z := ``value`` everywhere (0: removed);
- :class:`ShuffleZ` (``z_shuffled``): each env's z rows are permuted among its present humans,
  one uniformly random permutation per episode (z values stay those of the same crowd, attached
  to the wrong people; alpha stays with its human).

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from prism_rl.eval.ablations import ConstantAlpha
    >>> td = TensorDict({("prism", "alpha"): torch.rand(2, 15)}, batch_size=[2])
    >>> ConstantAlpha(0.0)(td)["prism", "alpha"].abs().sum().item()
    0.0
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.envs.transforms import Transform

from prism_rl import keys
from prism_rl.eval.config import ABLATIONS, AblationConfig

__all__ = ["ConstantAlpha", "ConstantZ", "ShuffleAgentRows", "ShuffleZ", "make_ablation"]


class _InputEdit(Transform):
    """Stateless edit of observation entries on every reset and step (specs unchanged)."""

    def __init__(self, in_keys: list[NestedKey]):
        keys_ = [unravel_key(k) for k in in_keys]
        super().__init__(in_keys=keys_, out_keys=keys_)

    def _edit(self, td: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError

    def _check(self, td: TensorDictBase) -> None:
        for key in self.in_keys:
            if td.get(key, None) is None:
                raise KeyError(f"{type(self).__name__}: {key} not found; append this transform after the PRISM "
                               "transforms (prism_rl.transforms.prism_transforms)")

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        self._check(next_tensordict)
        return self._edit(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)


class ConstantAlpha(_InputEdit):
    """alpha ``[*B, A]`` := ``value`` (``alpha_removed``)."""

    def __init__(self, value: float = 0.0, alpha_key: NestedKey = keys.PRISM_ALPHA):
        super().__init__([alpha_key])
        self.value = float(value)

    def _edit(self, td):
        alpha = td.get(self.in_keys[0])
        td.set(self.in_keys[0], torch.full_like(alpha, self.value))
        return td


class ConstantZ(_InputEdit):
    """z ``[*B, A, D]`` := ``value`` (``z_zeroed``)."""

    def __init__(self, value: float = 0.0, z_key: NestedKey = keys.PRISM_Z):
        super().__init__([z_key])
        self.value = float(value)

    def _edit(self, td):
        z = td.get(self.in_keys[0])
        td.set(self.in_keys[0], torch.full_like(z, self.value))
        return td


class ShuffleAgentRows(_InputEdit):
    """Permute a per-agent entry ``[*B, A]`` or ``[*B, A, D]`` across the present humans of each env.

    Per env, one uniformly random permutation of its valid non-robot slots (``("agents", "valid")``
    ``[*B, A]``) is drawn when an episode starts (detected as a change of ``("agents", "id")``
    ``[*B, A]``, new for every episode) and applied at every step of it; the robot slot and absent
    slots keep their own rows. A random permutation may leave some humans in place (with one
    human, none moves). Draws come from a generator seeded with ``seed``: transforms of several keys
    built with one seed move every key's rows the same way.
    """

    def __init__(self, key: NestedKey, seed: int = 0, valid_key: NestedKey = keys.AGENTS_VALID,
                 id_key: NestedKey = keys.AGENTS_ID, robot_index: int = 0):
        super().__init__([key, valid_key, id_key])
        self.key, self.valid_key, self.id_key = self.in_keys
        self.out_keys = [self.key]
        self.robot_index = int(robot_index)
        self.generator = torch.Generator().manual_seed(int(seed))
        self._sort_keys: torch.Tensor | None = None
        self._ids: torch.Tensor | None = None

    def _edit(self, td):
        x, valid, ids = td.get(self.key), td.get(self.valid_key).to(torch.bool), td.get(self.id_key)
        flat = x.shape == valid.shape
        if flat:
            x = x.unsqueeze(-1)
        if x.shape[:-1] != valid.shape or ids.shape != valid.shape:
            raise ValueError(f"{type(self).__name__}: {self.key} {list(td.get(self.key).shape)} must be [*B, A] or "
                             f"[*B, A, D] with valid and id [*B, A], got valid {list(valid.shape)}, id {list(ids.shape)}")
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
        source = torch.empty_like(dest).scatter_(-1, dest, src).to(x.device)
        out = x.gather(-2, source[..., None].expand_as(x))
        td.set(self.key, out.squeeze(-1) if flat else out)
        return td


class ShuffleZ(ShuffleAgentRows):
    """Permute z ``[*B, A, D]`` across the present humans of each env (``z_shuffled``): a
    :class:`ShuffleAgentRows` of ``("prism", "z")``; alpha stays with its human."""

    def __init__(self, seed: int = 0, z_key: NestedKey = keys.PRISM_Z, valid_key: NestedKey = keys.AGENTS_VALID,
                 id_key: NestedKey = keys.AGENTS_ID, robot_index: int = 0):
        super().__init__(z_key, seed, valid_key, id_key, robot_index)
        self.z_key = self.key


def make_ablation(name: str, config: AblationConfig | None = None) -> Transform | None:
    """The transform of ablation ``name`` (``none`` gives None)."""
    cfg = config or AblationConfig()
    if name not in ABLATIONS:
        raise ValueError(f"ablation={name!r} unknown; allowed: {', '.join(ABLATIONS)}")
    if name == "none":
        return None
    if name == "alpha_removed":
        return ConstantAlpha(cfg.alpha_value)
    if name == "z_zeroed":
        return ConstantZ(cfg.z_value)
    return ShuffleZ(cfg.shuffle_seed)
