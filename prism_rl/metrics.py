"""Phase-1 representation metrics (paper Table 1).

- :func:`stiffness_mae`: mean absolute error of a stiffness estimate ``[N]``.
- :func:`linear_probe_mae`: ridge least-squares probe ``mu ~ w.z + b`` fitted on frozen train
  embeddings, evaluated on test embeddings (predictions clipped to ``[0, 1]``), so rows without a
  regression head still get a stiffness MAE.
- :func:`manifold_rank`: Spearman correlation between all pairwise ``||z_i - z_j||_2`` and
  ``|mu_i - mu_j|`` (``i < j``), ties ranked by their average rank.
- :func:`reconstruction_ade`: average displacement error in metres of a reconstructed history: the
  mean over (valid) frames of the Euclidean position error.
- :func:`evaluation_subset`: the fixed, seeded subset of test samples the rank metric is computed on.

Inputs may be torch tensors or numpy arrays; all metrics are computed in float64 and returned as
Python floats.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

__all__ = [
    "DEFAULT_PROBE_RIDGE",
    "LinearProbe",
    "evaluation_subset",
    "fit_linear_probe",
    "linear_probe_mae",
    "manifold_rank",
    "rank_average",
    "reconstruction_ade",
    "spearman",
    "stiffness_mae",
]

#: Ridge strength of the linear probe, relative to the number of training samples, on standardised z.
DEFAULT_PROBE_RIDGE = 1e-3


def _as_f64(x, name: str) -> torch.Tensor:
    if isinstance(x, np.ndarray):
        x = torch.from_numpy(x)
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor or numpy array, got {type(x).__name__}")
    return x.detach().to(device="cpu", dtype=torch.float64)


def _check_pair(z: torch.Tensor, mu: torch.Tensor, fn: str, z_name: str = "z", mu_name: str = "mu") -> None:
    if z.dim() != 2:
        raise ValueError(f"{fn}: {z_name} must be [N, D], got shape {tuple(z.shape)}")
    if mu.dim() != 1 or mu.shape[0] != z.shape[0]:
        raise ValueError(
            f"{fn}: {mu_name} must be [N] with N = {z.shape[0]} (rows of {z_name}), got shape {tuple(mu.shape)}"
        )


def rank_average(x: np.ndarray) -> np.ndarray:
    """1-based ranks of a 1-D array, tied values sharing the average of their ranks.

    >>> rank_average(np.array([10.0, 20.0, 10.0, 30.0]))
    array([1.5, 3. , 1.5, 4. ])
    """
    x = np.asarray(x)
    if x.ndim != 1:
        raise ValueError(f"rank_average: x must be 1-D, got shape {x.shape}")
    n = x.shape[0]
    order = np.argsort(x, kind="mergesort")
    xs = x[order]
    new_group = np.empty(n, dtype=bool)
    new_group[:1] = True
    np.not_equal(xs[1:], xs[:-1], out=new_group[1:])
    starts = np.flatnonzero(new_group)
    ends = np.append(starts[1:], n)
    group_rank = (starts + ends - 1) / 2.0 + 1.0
    ranks = np.empty(n, dtype=np.float64)
    ranks[order] = group_rank[np.cumsum(new_group) - 1]
    return ranks


def spearman(a, b) -> float:
    """Spearman rank correlation of two equally long 1-D samples (average ranks for ties).

    Returns ``nan`` when either sample is constant (the correlation is undefined).
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim != 1 or a.shape != b.shape or a.shape[0] < 2:
        raise ValueError(f"spearman: needs two 1-D samples of equal length >= 2, got {a.shape} and {b.shape}")
    ra = rank_average(a)
    rb = rank_average(b)
    ra -= ra.mean()
    rb -= rb.mean()
    denom = np.sqrt((ra * ra).sum() * (rb * rb).sum())
    if denom == 0.0:
        return float("nan")
    return float((ra * rb).sum() / denom)


def manifold_rank(z, mu) -> float:
    """Manifold rank rho: Spearman correlation of ``{||z_i - z_j||}_{i<j}`` and ``{|mu_i - mu_j|}_{i<j}``.

    Args:
        z: ``[N, D]`` embeddings (``N >= 3``; the paper uses a fixed test subset, see
            :func:`evaluation_subset`).
        mu: ``[N]`` stiffness labels.

    Returns:
        rho in ``[-1, 1]`` (``nan`` when all distances or all label gaps are equal).
        Cost: ``N (N - 1) / 2`` pairs, about 2e6 for ``N = 2000``.

    >>> manifold_rank(np.array([[0.0], [1.0], [3.0]]), np.array([0.0, 0.2, 0.9]))
    1.0
    """
    z = _as_f64(z, "z")
    mu = _as_f64(mu, "mu")
    _check_pair(z, mu, "manifold_rank")
    if z.shape[0] < 3:
        raise ValueError(f"manifold_rank: needs N >= 3 samples (at least 3 pairs), got N={z.shape[0]}")
    dz = torch.pdist(z).numpy()
    dmu = torch.pdist(mu.unsqueeze(1)).numpy()
    return spearman(dz, dmu)


def stiffness_mae(mu_hat, mu) -> float:
    """Mean absolute error ``mean |mu_hat - mu|`` of stiffness estimates ``mu_hat`` ``[N]``."""
    mu_hat = _as_f64(mu_hat, "mu_hat")
    mu = _as_f64(mu, "mu")
    if mu_hat.shape != mu.shape or mu.dim() != 1 or mu.shape[0] == 0:
        raise ValueError(
            f"stiffness_mae: mu_hat and mu must both be [N], N >= 1; got {tuple(mu_hat.shape)} and {tuple(mu.shape)}"
        )
    return float((mu_hat - mu).abs().mean())


@dataclass
class LinearProbe:
    """A fitted ridge probe ``mu_hat = clip(((z - mean) / scale) @ weight + bias, low, high)``.

    Attributes (float64): ``mean`` ``[D]``, ``scale`` ``[D]``, ``weight`` ``[D]``, ``bias`` scalar, and
    the clip range ``low``, ``high``.
    """

    mean: torch.Tensor
    scale: torch.Tensor
    weight: torch.Tensor
    bias: float
    low: float = 0.0
    high: float = 1.0

    def predict(self, z) -> torch.Tensor:
        """``[N, D]`` -> ``[N]`` clipped predictions (float64)."""
        z = _as_f64(z, "z")
        if z.dim() != 2 or z.shape[1] != self.weight.shape[0]:
            raise ValueError(f"LinearProbe.predict: z must be [N, {self.weight.shape[0]}], got {tuple(z.shape)}")
        pred = ((z - self.mean) / self.scale) @ self.weight + self.bias
        return pred.clamp(self.low, self.high)


def fit_linear_probe(z, mu, ridge: float = DEFAULT_PROBE_RIDGE, clip: tuple[float, float] = (0.0, 1.0)) -> LinearProbe:
    """Closed-form ridge regression of ``mu`` ``[N]`` on standardised ``z`` ``[N, D]``.

    Solves ``(Xs^T Xs + ridge * N * I) w = Xs^T (mu - mean(mu))`` with ``Xs`` the centred, unit-variance
    features (constant features get scale 1); the intercept is not penalised.
    """
    z = _as_f64(z, "z")
    mu = _as_f64(mu, "mu")
    _check_pair(z, mu, "fit_linear_probe")
    if not ridge >= 0.0:
        raise ValueError(f"fit_linear_probe: ridge must be >= 0, got {ridge}")
    low, high = float(clip[0]), float(clip[1])
    if not low < high:
        raise ValueError(f"fit_linear_probe: clip must be (low, high) with low < high, got {clip}")
    n, d = z.shape
    mean = z.mean(dim=0)
    scale = z.std(dim=0, unbiased=False)
    scale = torch.where(scale > 0, scale, torch.ones_like(scale))
    xs = (z - mean) / scale
    y_mean = mu.mean()
    gram = xs.T @ xs + ridge * n * torch.eye(d, dtype=torch.float64)
    # lstsq tolerates a singular system when ridge = 0.
    weight = torch.linalg.lstsq(gram, xs.T @ (mu - y_mean)).solution
    return LinearProbe(mean=mean, scale=scale, weight=weight, bias=float(y_mean), low=low, high=high)


def linear_probe_mae(z_train, mu_train, z_test, mu_test, ridge: float = DEFAULT_PROBE_RIDGE) -> float:
    """Stiffness MAE of a linear probe on frozen ``z``: fit on ``(z_train [N, D], mu_train [N])``,
    report on ``(z_test [M, D], mu_test [M])``, predictions clipped to ``[0, 1]``."""
    probe = fit_linear_probe(z_train, mu_train, ridge=ridge)
    z_test = _as_f64(z_test, "z_test")
    mu_test = _as_f64(mu_test, "mu_test")
    _check_pair(z_test, mu_test, "linear_probe_mae", "z_test", "mu_test")
    return stiffness_mae(probe.predict(z_test), mu_test)


def reconstruction_ade(recon, target, frame_mask=None, position_dims: tuple[int, int] = (0, 1)) -> float:
    """Average displacement error: mean over frames of ``||p_hat - p||_2``.

    Args:
        recon: ``[N, T, F]`` reconstructed histories (positions in metres at ``position_dims``).
        target: ``[N, T, F]`` true histories.
        frame_mask: optional ``[N, T]`` bool, frames to average over (default: all).
        position_dims: feature indices of ``(px, py)`` (default ``(0, 1)`` of ``[px, py, vx, vy]``).

    Returns:
        ADE in the units of the positions (metres for PRISM histories).
    """
    recon = _as_f64(recon, "recon")
    target = _as_f64(target, "target")
    if recon.shape != target.shape or recon.dim() != 3:
        raise ValueError(
            f"reconstruction_ade: recon and target must both be [N, T, F]; got {tuple(recon.shape)} and {tuple(target.shape)}"
        )
    dims = list(position_dims)
    if len(dims) != 2 or max(dims) >= recon.shape[-1]:
        raise ValueError(f"reconstruction_ade: position_dims must be two indices < F={recon.shape[-1]}, got {position_dims}")
    err = torch.linalg.vector_norm(recon[..., dims] - target[..., dims], dim=-1)  # [N, T]
    if frame_mask is None:
        return float(err.mean())
    mask = torch.as_tensor(frame_mask).to(device="cpu", dtype=torch.bool)
    if mask.shape != err.shape:
        raise ValueError(f"reconstruction_ade: frame_mask must be [N, T] = {tuple(err.shape)}, got {tuple(mask.shape)}")
    if not mask.any():
        raise ValueError("reconstruction_ade: frame_mask selects no frame")
    return float(err[mask].mean())


def evaluation_subset(n: int, size: int = 2000, seed: int = 0) -> torch.Tensor:
    """Sorted indices of a fixed random subset of ``min(size, n)`` of ``n`` samples (seeded, so every
    row of Table 1 is scored on the same samples)."""
    if n < 1 or size < 1:
        raise ValueError(f"evaluation_subset: n and size must be >= 1, got n={n}, size={size}")
    if size >= n:
        return torch.arange(n)
    g = torch.Generator().manual_seed(seed)
    return torch.randperm(n, generator=g)[:size].sort().values
