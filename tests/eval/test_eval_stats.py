"""Confidence intervals against known cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from prism_rl.eval.stats import bootstrap_ci, interval, paired_interval, rate_t_interval, t_interval, wilson_interval


def _rate(values):
    v = np.asarray(values, dtype=float)
    return (v, np.ones_like(v))


def test_constant_sample_has_zero_width():
    est, lo, hi = bootstrap_ci(np.full(200, 0.7), n_boot=500)
    assert est == pytest.approx(0.7) and lo == pytest.approx(0.7) and hi == pytest.approx(0.7)
    ci = interval([[_rate(np.ones(50))], [_rate(np.ones(80))], [_rate(np.ones(30))]], n_boot=300)
    assert (ci.estimate, ci.low, ci.high, ci.seeds, ci.episodes) == (1.0, 1.0, 1.0, 3, 160)
    assert ci.method == "hierarchical"


def test_bootstrap_matches_analytic_normal_interval():
    x = np.random.default_rng(123).normal(3.0, 2.0, size=4000)
    est, lo, hi = bootstrap_ci(x, n_boot=4000, seed=1)
    half = 1.959964 * x.std(ddof=1) / math.sqrt(x.size)
    assert est == pytest.approx(x.mean())
    assert lo == pytest.approx(x.mean() - half, abs=0.1 * half)
    assert hi == pytest.approx(x.mean() + half, abs=0.1 * half)


def test_bootstrap_of_a_rate_matches_binomial_interval():
    x = (np.random.default_rng(5).random(2000) < 0.8).astype(float)
    p = x.mean()
    half = 1.959964 * math.sqrt(p * (1 - p) / x.size)
    _, lo, hi = bootstrap_ci(x, n_boot=4000, seed=2)
    assert hi - lo == pytest.approx(2 * half, rel=0.1)


def test_one_seed_is_the_episode_bootstrap():
    """With one seed both methods are the episode bootstrap (t needs >= 2 seeds and is not tried)."""
    x = np.random.default_rng(0).random(300)
    a = interval([[_rate(x)]], n_boot=1000, seed=3)
    b = interval([[_rate(x)]], n_boot=1000, seed=3, method="t")  # t needs >= 2 seeds: falls back
    assert a.method == b.method == "bootstrap"
    assert (a.low, a.high) == (b.low, b.high)


def test_seed_variation_widens_the_interval():
    rng = np.random.default_rng(0)
    seeds = [[_rate(rng.random(500) < p)] for p in (0.6, 0.75, 0.9)]
    pooled = interval([[(np.concatenate([s[0][0] for s in seeds]), np.ones(1500))]], n_boot=2000)
    hier = interval(seeds, n_boot=2000)
    assert hier.estimate == pytest.approx(np.mean(hier.per_seed))
    assert hier.width > 2 * pooled.width  # between-seed spread dominates the episode noise


def test_t_interval_known_value():
    pytest.importorskip("scipy")
    lo, hi = t_interval([0.8, 0.85, 0.9])
    # mean 0.85, sd 0.05, t_{0.975, 2} = 4.302653
    assert lo == pytest.approx(0.85 - 4.302653 * 0.05 / math.sqrt(3), abs=1e-6)
    assert hi == pytest.approx(0.85 + 4.302653 * 0.05 / math.sqrt(3), abs=1e-6)
    # a mean that is not a rate (terms outside [0, 1]) keeps the plain t interval
    ci = interval([[_rate([2.0, 3.0])], [_rate([2.5, 3.5])], [_rate([3.0, 4.0])]], method="t")
    assert ci.method == "t" and (ci.low, ci.high) == pytest.approx(t_interval([2.5, 3.0, 3.5]))


def test_rate_intervals_stay_inside_0_1():
    """Rates near 0 or 1, where the plain t interval runs outside [0, 1], get the logit-scale t interval."""
    pytest.importorskip("scipy")
    seeds = [[_rate([1] * 50)], [_rate([1] * 45 + [0] * 5)], [_rate([1] * 43 + [0] * 7)]]
    ci = interval(seeds, method="t")
    assert ci.method == "logit_t" and ci.estimate == pytest.approx(0.92)
    assert t_interval(ci.per_seed)[1] > 1.0
    assert 0.0 <= ci.low < ci.estimate < ci.high <= 1.0
    assert (ci.low, ci.high) == pytest.approx(rate_t_interval(ci.per_seed, episodes=50))
    low = interval([[_rate([0] * 50)], [_rate([1] + [0] * 49)], [_rate([0] * 50)]], method="t")
    assert t_interval(low.per_seed)[0] < 0.0 and 0.0 <= low.low < low.estimate < low.high <= 1.0
    same = interval([[_rate([1, 0])], [_rate([0, 1])]], method="t")
    assert (same.low, same.high) == (0.5, 0.5)
    # one seed of a binary rate: Wilson's score interval
    one = interval([[_rate([1] * 50)]], method="t")
    assert one.method == "wilson" and one.high == 1.0 and one.low == pytest.approx(0.92865, abs=1e-4)
    # a paired difference of rates keeps the plain t interval (it lives in [-1, 1])
    diff = interval([[_rate([1, 1]), _rate([0, 1])], [_rate([1, 0]), _rate([0, 0])]], method="t")
    assert diff.method == "t"


def test_wilson_interval_known_values():
    pytest.importorskip("scipy")
    lo, hi = wilson_interval(8, 10)
    assert (lo, hi) == pytest.approx((0.4902, 0.9433), abs=1e-4)
    assert wilson_interval(0, 20)[0] == 0.0 and wilson_interval(20, 20)[1] == 1.0
    with pytest.raises(ValueError, match="successes=11 must lie in"):
        wilson_interval(11, 10)


def test_paired_difference_cancels_shared_episode_noise():
    rng = np.random.default_rng(1)
    base = rng.normal(20.0, 5.0, size=400)  # episode difficulty shared by both methods
    a, b = base + 0.5, base.copy()
    ones = np.ones(400)
    paired = paired_interval([(a, ones)], [(b, ones)], n_boot=1000)
    assert (paired.estimate, paired.low, paired.high) == pytest.approx((0.5, 0.5, 0.5))
    same = paired_interval([(b, ones), (b, ones)], [(b, ones), (b, ones)], n_boot=500)
    assert same.low == same.high == 0.0


def test_success_conditioned_mean_with_no_success_is_nan():
    zero = np.zeros(10)
    ci = interval([[(zero, zero)]], n_boot=100)
    assert math.isnan(ci.estimate) and ci.seeds == 0


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match=r"level=1.5 must be in \(0, 1\)"):
        interval([[_rate([1.0])]], level=1.5)
    with pytest.raises(ValueError, match="method='wald' unknown; allowed: hierarchical, t"):
        interval([[_rate([1.0])]], method="wald")
    with pytest.raises(ValueError, match="2 seeds of A but 1 of B"):
        paired_interval([_rate([1.0]), _rate([1.0])], [_rate([1.0])])
