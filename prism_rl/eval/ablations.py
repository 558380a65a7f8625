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
from tensordict.utils import NestedKey
from torchrl.envs.transforms import Transform

from prism_rl import keys
from prism_rl.eval.config import ABLATIONS, AblationConfig
from prism_rl.transforms.edits import InputEdit, ShuffleAgentRows

_AFTER_PRISM = "append this transform after the PRISM transforms (prism_rl.transforms.prism_transforms)"

__all__ = ["ConstantAlpha", "ConstantZ", "ShuffleZ", "make_ablation"]


class ConstantAlpha(InputEdit):
    """alpha ``[*B, A]`` := ``value`` (``alpha_removed``)."""

    hint = _AFTER_PRISM

    def __init__(self, value: float = 0.0, alpha_key: NestedKey = keys.PRISM_ALPHA):
        super().__init__([alpha_key])
        self.value = float(value)

    def _edit(self, td):
        alpha = td.get(self.in_keys[0])
        td.set(self.in_keys[0], torch.full_like(alpha, self.value))
        return td


class ConstantZ(InputEdit):
    """z ``[*B, A, D]`` := ``value`` (``z_zeroed``)."""

    hint = _AFTER_PRISM

    def __init__(self, value: float = 0.0, z_key: NestedKey = keys.PRISM_Z):
        super().__init__([z_key])
        self.value = float(value)

    def _edit(self, td):
        z = td.get(self.in_keys[0])
        td.set(self.in_keys[0], torch.full_like(z, self.value))
        return td


class ShuffleZ(ShuffleAgentRows):
    """Permute z ``[*B, A, D]`` across the present humans of each env (``z_shuffled``): a
    :class:`~prism_rl.transforms.edits.ShuffleAgentRows` of ``("prism", "z")``; alpha stays with its human."""

    hint = _AFTER_PRISM

    def __init__(self, seed: int = 0, z_key: NestedKey = keys.PRISM_Z, valid_key: NestedKey = keys.AGENTS_VALID,
                 id_key: NestedKey = keys.AGENTS_ID, robot_index: int = 0):
        super().__init__([z_key], seed, valid_key, id_key, robot_index)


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
