"""Confidence intervals for Table 2: across training seeds, with an episode bootstrap within a seed.

A metric of one evaluation (one training seed, ``n`` episodes) is a ratio ``sum(x) / sum(w)`` of
per-episode terms (:func:`prism_rl.eval.episodes.metric_terms`: rates have ``w = 1``; nav time and
path length are means over successes, ``w`` = success flag). The reported estimate of a method is
the mean over its ``S`` training seeds of the per-seed values.

Intervals (level ``1 - a``, :class:`~prism_rl.eval.config.CIConfig`):

- ``hierarchical`` (default): a two-stage percentile bootstrap. Each replicate draws ``S`` seeds
  with replacement and, independently for each drawn seed, its ``n`` episodes with replacement,
  and averages the per-seed values; the interval is the ``a/2`` and ``1 - a/2`` quantiles of the
  replicates. It carries both sources of variation (which training run, which episodes); with
  one seed it is the plain episode bootstrap. With few seeds (3) the seed stage can only draw a
  few distinct combinations, so it tends to be narrow: prefer ``t`` or more seeds for claims.
- ``t``: ``mean +- t_{1 - a/2, S - 1} * sd / sqrt(S)`` over the per-seed values (needs ``S >= 2``;
  with one seed the episode bootstrap is used instead and the result says so). For a *rate* (a
  metric whose per-episode terms lie in [0, 1] with ``w = 1``: success, collisions, timeout,
  intrusion ratio) the interval is taken on the logit scale and mapped back
  (:func:`rate_t_interval`, ``method="logit_t"``), so it stays inside [0, 1]; a binary rate of one
  seed gets Wilson's score interval (:func:`wilson_interval`, ``method="wilson"``). Differences
  and means over successes keep the plain t interval.

Paired differences ``A - B`` (e.g. PRISM - HEIGHT) are computed on the *same* episodes: per seed
pair, the bootstrap draws one set of episode indices and applies it to both methods, so the
scenario-to-scenario variation cancels; seeds are paired by training seed number.

Examples:
    >>> import numpy as np
    >>> from prism_rl.eval.stats import interval
    >>> ci = interval([[(np.ones(50), np.ones(50))]], n_boot=200, seed=0)  # one seed: [(x, w)]
    >>> (ci.estimate, ci.low, ci.high)
    (1.0, 1.0, 1.0)
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from prism_rl.eval.config import CI_METHODS, check

__all__ = ["Interval", "interval", "paired_interval", "bootstrap_ci", "t_interval", "rate_t_interval",
           "wilson_interval"]

#: A group: one training seed's terms. Single method: ``[(x, w)]``; paired: ``[(xa, wa), (xb, wb)]``.
Terms = Sequence[tuple[np.ndarray, np.ndarray]]
#: Bootstrap replicates resampled at once per block (memory: block x n floats).
_BLOCK = 512


@dataclass
class Interval:
    """An estimate with its confidence interval.

    Attributes:
        estimate: mean over seeds of the per-seed values (NaN when no seed has a defined value).
        low, high: interval bounds (NaN when undefined).
        seeds: seeds with a defined value; episodes: episodes per seed (their sum).
        method: the method actually used (``hierarchical``, ``t``, ``logit_t`` for rates,
            ``wilson`` for a binary rate of one seed, or ``bootstrap`` for one seed).
        per_seed: the per-seed values.
    """

    estimate: float
    low: float
    high: float
    seeds: int
    episodes: int
    method: str
    per_seed: tuple[float, ...] = ()

    @property
    def width(self) -> float:
        return self.high - self.low


def _as_terms(groups: Sequence[Terms]) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    out = []
    for g, group in enumerate(groups):
        check(isinstance(group, (list, tuple)) and len(group) in (1, 2)
              and all(isinstance(t, (list, tuple)) and len(t) == 2 for t in group),
              f"seed group {g} must be [(x, w)] or [(xa, wa), (xb, wb)]")
        terms = [(np.asarray(x, dtype=np.float64).reshape(-1), np.asarray(w, dtype=np.float64).reshape(-1))
                 for x, w in group]
        n = terms[0][0].shape[0]
        for x, w in terms:
            check(x.shape == w.shape == (n,), f"seed group {g}: x and w must be 1-D of one length, got "
                                              f"{[t[0].shape for t in terms]} / {[t[1].shape for t in terms]}")
        check(n >= 1, f"seed group {g} has no episode")
        out.append(terms)
    check(len(out) >= 1, "no seed group given")
    return out


def _value(terms, idx: np.ndarray | None = None) -> np.ndarray | float:
    """Per-seed value ``sum_k sign_k * sum(x_k) / sum(w_k)`` (signs +, -) over all episodes, or over
    the resampled episode indices ``idx`` ``[M, n]`` per row; NaN where a denominator is 0."""
    total = 0.0
    for sign, (x, w) in zip((1.0, -1.0), terms):
        if idx is None:
            num, den = x.sum(), w.sum()
        else:
            num, den = x[idx].sum(-1), w[idx].sum(-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            total = total + sign * np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
    return total


def _is_rate(terms) -> str | None:
    """``"binary"`` (0 / 1 terms) or ``"fraction"`` (terms in [0, 1]) for a single-method rate
    (``w = 1`` for every episode of every seed), else None."""
    if any(len(t) != 1 for t in terms):
        return None
    xs = [t[0][0] for t in terms]
    if not all((t[0][1] == 1.0).all() for t in terms) or not all(((x >= 0) & (x <= 1)).all() for x in xs):
        return None
    return "binary" if all(((x == 0) | (x == 1)).all() for x in xs) else "fraction"


def _resampled(terms, replicates: int, rng: np.random.Generator) -> np.ndarray:
    """``[replicates]`` per-seed values over episode resamples (same indices for all terms: paired)."""
    n = terms[0][0].shape[0]
    out = np.empty(replicates)
    for start in range(0, replicates, _BLOCK):
        m = min(_BLOCK, replicates - start)
        out[start:start + m] = _value(terms, rng.integers(0, n, size=(m, n)))
    return out


def _quantiles(values: np.ndarray, level: float) -> tuple[float, float]:
    values = values[np.isfinite(values)]
    if values.size == 0:
        return float("nan"), float("nan")
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(values, [a, 1.0 - a])
    return float(lo), float(hi)


def interval(groups: Sequence[Terms], *, level: float = 0.95, method: str = "hierarchical", n_boot: int = 2000,
             seed: int = 0) -> Interval:
    """Estimate and CI of a metric (single method: each group ``[(x, w)]``; paired: ``[(xa, wa), (xb, wb)]``).

    Args:
        groups: one entry per training seed; ``x``, ``w`` ``[n_s]`` per-episode terms (paired
            terms of one seed share their episode order).
        level: coverage in (0, 1). method: ``hierarchical`` | ``t`` (see the module docstring).
        n_boot: bootstrap replicates. seed: bootstrap generator seed.
    """
    check(0.0 < level < 1.0, f"level={level!r} must be in (0, 1)")
    check(method in CI_METHODS, f"method={method!r} unknown; allowed: {', '.join(CI_METHODS)}")
    check(isinstance(n_boot, int) and n_boot >= 2, f"n_boot={n_boot!r} must be an int >= 2")
    all_terms = _as_terms(groups)
    values = np.asarray([_value(t) for t in all_terms], dtype=np.float64)
    defined = np.isfinite(values)
    terms = [t for t, d in zip(all_terms, defined) if d]
    episodes = int(sum(t[0][0].shape[0] for t in terms))
    s = len(terms)
    if s == 0:
        nan = float("nan")
        return Interval(nan, nan, nan, 0, episodes, method, tuple(values.tolist()))
    estimate = float(values[defined].mean())
    rng = np.random.default_rng(seed)
    rate = _is_rate(terms)
    if method == "t" and s >= 2 and rate:
        lo, hi = rate_t_interval(values[defined], level, episodes=[t[0][0].shape[0] for t in terms])
        return Interval(estimate, lo, hi, s, episodes, "logit_t", tuple(values.tolist()))
    if method == "t" and s == 1 and rate == "binary":
        x = terms[0][0][0]
        lo, hi = wilson_interval(int(round(x.sum())), x.shape[0], level)
        return Interval(estimate, lo, hi, 1, episodes, "wilson", tuple(values.tolist()))
    if method == "t" and s >= 2:
        lo, hi = t_interval(values[defined], level)
        return Interval(estimate, lo, hi, s, episodes, "t", tuple(values.tolist()))
    if s == 1:
        lo, hi = _quantiles(_resampled(terms[0], n_boot, rng), level)
        return Interval(estimate, lo, hi, 1, episodes, "bootstrap", tuple(values.tolist()))
    # hierarchical: inner[j] holds, per replicate b and draw position p, an independent episode resample of seed j
    inner = np.stack([_resampled(t, n_boot * s, rng).reshape(n_boot, s) for t in terms])  # [S, B, S]
    drawn = rng.integers(0, s, size=(n_boot, s))  # which seed sits at each draw position
    reps = inner[drawn, np.arange(n_boot)[:, None], np.arange(s)[None, :]]  # [B, S]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a replicate whose drawn seeds are all undefined
        replicate_means = np.nanmean(reps, axis=1)
    lo, hi = _quantiles(replicate_means, level)
    return Interval(estimate, lo, hi, s, episodes, "hierarchical", tuple(values.tolist()))


def paired_interval(a_groups: Sequence[tuple[np.ndarray, np.ndarray]], b_groups: Sequence[tuple[np.ndarray, np.ndarray]],
                    **kwargs) -> Interval:
    """CI of ``A - B`` from per-seed ``(x, w)`` of A and B on the same episodes, seed pairs in order."""
    check(len(a_groups) == len(b_groups), f"paired_interval: {len(a_groups)} seeds of A but {len(b_groups)} of B")
    return interval([[a, b] for a, b in zip(a_groups, b_groups)], **kwargs)


def bootstrap_ci(x, *, level: float = 0.95, n_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """Percentile bootstrap CI of the mean of one sample ``x`` ``[n]``: ``(mean, low, high)``."""
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    ci = interval([[(x, np.ones_like(x))]], level=level, n_boot=n_boot, seed=seed)
    return ci.estimate, ci.low, ci.high


def t_interval(values, level: float = 0.95) -> tuple[float, float]:
    """Student-t interval of the mean of ``values`` ``[S]`` (S >= 2)."""
    from scipy.stats import t as student_t

    v = np.asarray(values, dtype=np.float64).reshape(-1)
    check(v.size >= 2, f"t_interval needs >= 2 values, got {v.size}")
    half = float(student_t.ppf(0.5 + level / 2.0, v.size - 1)) * float(v.std(ddof=1)) / math.sqrt(v.size)
    m = float(v.mean())
    return m - half, m + half


def rate_t_interval(values, level: float = 0.95, episodes=None) -> tuple[float, float]:
    """Student-t interval across seeds of the mean of rates ``values`` ``[S]`` (S >= 2) on the logit
    scale, mapped back: inside [0, 1] whatever the spread.

    Each per-seed rate ``p`` of ``n`` episodes (``episodes``: one count per seed or one for all;
    None: ``p`` clipped to [1e-4, 1 - 1e-4]) enters as the empirical logit
    ``log((p n + 0.5) / (n - p n + 0.5))``, so 0 and 1 stay finite. The bounds are widened, where
    needed, to hold the arithmetic mean of the rates (what the tables report); seeds that agree
    exactly give that value as both bounds.

    Examples:
        >>> lo, hi = rate_t_interval([0.9, 1.0, 0.86], episodes=50)
        >>> 0.0 <= lo < 0.92 < hi <= 1.0
        True
        >>> t_interval([0.9, 1.0, 0.86])[1] > 1.0  # the plain t interval runs past 1
        True
    """
    from scipy.special import expit, logit
    from scipy.stats import t as student_t

    p = np.asarray(values, dtype=np.float64).reshape(-1)
    check(p.size >= 2, f"rate_t_interval needs >= 2 values, got {p.size}")
    check(bool(((p >= 0) & (p <= 1)).all()), f"rate_t_interval: rates must lie in [0, 1], got {p.tolist()}")
    mean = float(p.mean())
    if np.all(p == p[0]):
        return mean, mean
    if episodes is None:
        z = logit(np.clip(p, 1e-4, 1 - 1e-4))
    else:
        n = np.broadcast_to(np.asarray(episodes, dtype=np.float64), p.shape)
        check(bool((n >= 1).all()), f"rate_t_interval: episodes must be >= 1, got {np.asarray(episodes).tolist()}")
        z = np.log((p * n + 0.5) / (n - p * n + 0.5))
    half = float(student_t.ppf(0.5 + level / 2.0, p.size - 1)) * float(z.std(ddof=1)) / math.sqrt(p.size)
    m = float(z.mean())
    return min(float(expit(m - half)), mean), max(float(expit(m + half)), mean)


def wilson_interval(successes: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson's score interval of a binomial proportion ``successes / n`` (inside [0, 1]).

    Examples:
        >>> lo, hi = wilson_interval(50, 50)
        >>> round(lo, 3), hi
        (0.929, 1.0)
    """
    from scipy.stats import norm

    check(isinstance(n, (int, np.integer)) and n >= 1, f"wilson_interval: n={n!r} must be an int >= 1")
    check(0 <= successes <= n, f"wilson_interval: successes={successes!r} must lie in [0, n={n}]")
    z = float(norm.ppf(0.5 + level / 2.0))
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    lo, hi = max(0.0, centre - half), min(1.0, centre + half)
    if successes == 0:
        lo = 0.0
    if successes == n:
        hi = 1.0
    return lo, hi
