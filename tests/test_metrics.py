"""Phase-1 metrics: Spearman with ties, manifold rank, MAE, linear probe, ADE."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch

from prism_rl.metrics import (
    evaluation_subset,
    fit_linear_probe,
    linear_probe_mae,
    manifold_rank,
    rank_average,
    reconstruction_ade,
    spearman,
    stiffness_mae,
)


def test_rank_average_hand_computed() -> None:
    np.testing.assert_array_equal(rank_average(np.array([3.0, 1.0, 3.0, 2.0, 3.0])), [4.0, 1.0, 4.0, 2.0, 4.0])


def test_spearman_hand_computed_with_ties() -> None:
    # ranks a: [1, 2.5, 2.5, 4]; ranks b: [2, 1, 3, 4]
    # centred: a [-1.5, 0, 0, 1.5], b [-0.5, -1.5, 0.5, 1.5]; cov = 0.75 + 2.25 = 3.0
    # |a| = sqrt(4.5), |b| = sqrt(5) -> rho = 3 / sqrt(22.5)
    rho = spearman([0.1, 0.5, 0.5, 0.9], [2.0, 1.0, 3.0, 4.0])
    assert rho == pytest.approx(3.0 / math.sqrt(22.5), rel=1e-12)
    assert math.isnan(spearman([1.0, 1.0, 1.0], [1.0, 2.0, 3.0]))


def test_manifold_rank_matches_scipy_with_ties() -> None:
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(0)
    z = rng.normal(size=(60, 5))
    mu = rng.integers(0, 6, size=60) / 5.0  # coarse labels: many tied |mu_i - mu_j|
    dz = [np.linalg.norm(z[i] - z[j]) for i, j in itertools.combinations(range(60), 2)]
    dmu = [abs(mu[i] - mu[j]) for i, j in itertools.combinations(range(60), 2)]
    expected = stats.spearmanr(dz, dmu).statistic
    assert manifold_rank(z, mu) == pytest.approx(expected, abs=1e-12)
    assert manifold_rank(torch.from_numpy(z), torch.from_numpy(mu)) == pytest.approx(expected, abs=1e-12)


def test_manifold_rank_extremes() -> None:
    mu = torch.arange(20, dtype=torch.float64) / 32.0  # binary-exact gaps: ties are exact
    assert manifold_rank(mu.unsqueeze(1) * 4.0, mu) == pytest.approx(1.0)
    # An embedding that ignores mu (constant along the label axis, random elsewhere) is near 0.
    g = torch.Generator().manual_seed(0)
    mu_r = torch.rand(400, generator=g)
    assert abs(manifold_rank(torch.randn(400, 8, generator=g), mu_r)) < 0.05


def test_stiffness_mae() -> None:
    assert stiffness_mae(torch.tensor([0.1, 0.5, 1.0]), torch.tensor([0.2, 0.5, 0.7])) == pytest.approx(0.4 / 3)


def test_linear_probe_recovers_linear_relation_and_clips() -> None:
    g = torch.Generator().manual_seed(1)
    z_train = torch.randn(500, 6, generator=g) * torch.tensor([1.0, 10.0, 0.1, 1.0, 1.0, 0.0])
    w = torch.tensor([0.1, 0.02, 1.0, 0.0, 0.0, 0.0])
    mu_train = (0.5 + z_train @ w).clamp(0, 1)
    z_test = torch.randn(200, 6, generator=g) * torch.tensor([1.0, 10.0, 0.1, 1.0, 1.0, 0.0])
    mu_test = (0.5 + z_test @ w).clamp(0, 1)
    probe = fit_linear_probe(z_train, mu_train)
    pred = probe.predict(z_test)
    assert pred.min() >= 0.0 and pred.max() <= 1.0
    assert linear_probe_mae(z_train, mu_train, z_test, mu_test) < 0.05
    # Without information in z the probe predicts about the train mean.
    mu_noise = torch.rand(500, generator=g)
    mae = linear_probe_mae(torch.randn(500, 6, generator=g), mu_noise, torch.randn(200, 6, generator=g), torch.rand(200, generator=g))
    assert 0.2 < mae < 0.3  # E|U - 0.5| = 0.25 for U ~ Uniform(0, 1)


def test_linear_probe_exact_on_noiseless_data() -> None:
    z = torch.tensor([[0.0], [1.0], [2.0], [3.0]])
    mu = torch.tensor([0.1, 0.3, 0.5, 0.7])
    probe = fit_linear_probe(z, mu, ridge=0.0)
    torch.testing.assert_close(probe.predict(torch.tensor([[1.5], [10.0]])), torch.tensor([0.4, 1.0], dtype=torch.float64))


def test_reconstruction_ade_hand_computed() -> None:
    target = torch.zeros(2, 3, 4)
    recon = torch.zeros(2, 3, 4)
    recon[0, 0, :2] = torch.tensor([3.0, 4.0])  # 5 m
    recon[1, 2, :2] = torch.tensor([0.0, 1.0])  # 1 m
    recon[:, :, 2:] = 100.0  # velocities do not count
    assert reconstruction_ade(recon, target) == pytest.approx(6.0 / 6)
    mask = torch.tensor([[True, True, False], [False, False, True]])
    assert reconstruction_ade(recon, target, mask) == pytest.approx(6.0 / 3)


def test_evaluation_subset_is_fixed_and_sorted() -> None:
    a = evaluation_subset(10_000, 2000, seed=3)
    assert a.shape == (2000,) and torch.equal(a, evaluation_subset(10_000, 2000, seed=3))
    assert torch.all(a[1:] > a[:-1])
    assert torch.equal(evaluation_subset(50, 2000), torch.arange(50))


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: manifold_rank(torch.zeros(5), torch.zeros(5)), "z must be \\[N, D\\]"),
        (lambda: manifold_rank(torch.zeros(5, 2), torch.zeros(4)), "mu must be \\[N\\] with N = 5"),
        (lambda: manifold_rank(torch.zeros(2, 2), torch.zeros(2)), "N >= 3"),
        (lambda: stiffness_mae(torch.zeros(3), torch.zeros(4)), "mu_hat and mu must both be \\[N\\]"),
        (lambda: reconstruction_ade(torch.zeros(2, 3, 4), torch.zeros(2, 3, 2)), "recon and target must both be"),
        (lambda: reconstruction_ade(torch.zeros(2, 3, 4), torch.zeros(2, 3, 4), torch.zeros(2, 3, dtype=torch.bool)), "selects no frame"),
        (lambda: fit_linear_probe(torch.zeros(4, 2), torch.zeros(4), ridge=-1.0), "ridge must be >= 0"),
    ],
)
def test_bad_input(call, message) -> None:
    with pytest.raises(ValueError, match=message):
        call()
