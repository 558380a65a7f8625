"""Rank-N-Contrast (Zha et al., NeurIPS 2023) for a scalar label, vectorised.

For a batch of embeddings ``z`` ``[B, D]`` with labels ``mu`` ``[B]``, with similarity
``s_ij = -||z_i - z_j||_2 / tau`` and label distance ``d_ij = |mu_i - mu_j|``::

    L = 1 / (B (B - 1)) * sum_i sum_{k != i} -log( exp(s_ik) / sum_{j != i, d_ij >= d_ik} exp(s_ij) )

This is the official implementation's normalisation and tie rule: every ``j`` whose label distance
ties with the positive's is in the denominator, and the positive ``k`` is in its own denominator.

The reference implementation loops over ``k`` (``O(B^3)``). Here every anchor's row is sorted by label
distance once; the denominator of the positive at sorted position ``m`` is then a suffix
log-sum-exp over positions ``>= first(m)``, where ``first(m)`` is the first position of ``m``'s tie
group. One ``logcumsumexp`` over the flipped rows gives all suffixes: ``O(B^2 log B)`` time,
``O(B^2)`` memory, and no ``exp`` of unbounded values.
"""

from __future__ import annotations

import torch

__all__ = ["pairwise_distance", "rnc_loss", "DISTANCE_EPS"]

#: Squared distances are clamped to at least this before the square root. ``d sqrt(x) / dx`` is
#: infinite at 0; the clamp makes the gradient exactly 0 there (the subgradient of ``||.||`` at 0),
#: so identical embeddings give finite gradients. ``sqrt(1e-12) = 1e-6`` is far below any ``tau``.
DISTANCE_EPS = 1e-12


def pairwise_distance(z: torch.Tensor, eps: float = DISTANCE_EPS) -> torch.Tensor:
    """Euclidean distances between all rows of ``z``, with a gradient guard at zero distance.

    Args:
        z: ``[B, D]`` embeddings.
        eps: squared distances below ``eps`` are raised to ``eps`` (gradient 0 there).

    Returns:
        ``[B, B]`` distances, ``~sqrt(eps)`` on the diagonal and between identical rows.

    Computed through the Gram matrix (``O(B^2)`` memory instead of ``O(B^2 D)``) after centring the
    batch, which is exact for distances and keeps the cancellation error of ``|a|^2 + |b|^2 - 2 a.b``
    small.
    """
    zc = z - z.mean(dim=0, keepdim=True)
    sq_norm = zc.pow(2).sum(dim=-1)
    sq = sq_norm.unsqueeze(1) + sq_norm.unsqueeze(0) - 2.0 * (zc @ zc.transpose(0, 1))
    return sq.clamp_min(eps).sqrt()


def _check_inputs(z: torch.Tensor, mu: torch.Tensor, temperature: float) -> None:
    if not isinstance(z, torch.Tensor) or z.dim() != 2:
        shape = tuple(z.shape) if isinstance(z, torch.Tensor) else type(z).__name__
        raise ValueError(f"rnc_loss: z must be a [B, D] tensor, got {shape}")
    if not isinstance(mu, torch.Tensor) or mu.dim() != 1:
        shape = tuple(mu.shape) if isinstance(mu, torch.Tensor) else type(mu).__name__
        raise ValueError(f"rnc_loss: mu must be a [B] tensor, got {shape}")
    if mu.shape[0] != z.shape[0]:
        raise ValueError(
            f"rnc_loss: mu has {mu.shape[0]} labels but z has {z.shape[0]} rows; they must match"
        )
    if z.shape[0] < 2:
        raise ValueError(f"rnc_loss: needs a batch of at least 2 samples, got B={z.shape[0]}")
    if not z.is_floating_point():
        raise ValueError(f"rnc_loss: z must be a floating-point tensor, got dtype {z.dtype}")
    if not float(temperature) > 0.0:
        raise ValueError(f"rnc_loss: temperature must be > 0, got {temperature}")
    if not bool(torch.isfinite(mu).all()):
        raise ValueError("rnc_loss: mu must be finite (NaN marks the robot / padding: select targets first)")


def rnc_loss(
    z: torch.Tensor,
    mu: torch.Tensor,
    temperature: float = 2.0,
    eps: float = DISTANCE_EPS,
) -> torch.Tensor:
    """Rank-N-Contrast loss with the official ``1 / (B (B - 1))`` normalisation.

    Args:
        z: ``[B, D]`` embeddings (``B >= 2``).
        mu: ``[B]`` scalar labels (any real values; the paper's stiffness lies in ``[0, 1]``).
        temperature: ``tau > 0`` in ``s_ij = -||z_i - z_j|| / tau`` (paper and reference: 2.0).
        eps: gradient guard of the distance, see :data:`DISTANCE_EPS`.

    Returns:
        Scalar loss (0-dim tensor, dtype of ``z``).

    Examples:
        >>> import torch
        >>> z = torch.tensor([[0.0], [1.0], [3.0]])
        >>> mu = torch.tensor([0.0, 0.1, 0.5])
        >>> round(rnc_loss(z, mu).item(), 4)
        0.2102
    """
    _check_inputs(z, mu, temperature)
    mu = mu.to(z.dtype)
    logits = -pairwise_distance(z, eps) / temperature  # [B, B]
    label_dist = (mu.unsqueeze(1) - mu.unsqueeze(0)).abs()  # [B, B]
    # The anchor itself gets label distance -1: a stable sort puts it first in its own row, and
    # dropping sorted column 0 removes it (cheaper than gathering the off-diagonal entries).
    label_dist.diagonal().fill_(-1.0)
    label_sorted, order = label_dist.sort(dim=1, stable=True)
    label_sorted = label_sorted[:, 1:].contiguous()  # [B, B-1]
    logits_sorted = logits.gather(1, order)[:, 1:]  # [B, B-1]

    # suffix_lse[i, m] = logsumexp(logits_sorted[i, m:]).
    suffix_lse = torch.logcumsumexp(logits_sorted.flip(1), dim=1).flip(1)
    # First sorted position of each entry's tie group: all tied j belong to the denominator.
    first = torch.searchsorted(label_sorted, label_sorted, side="left")
    denominators = suffix_lse.gather(1, first)

    return (denominators - logits_sorted).mean()
