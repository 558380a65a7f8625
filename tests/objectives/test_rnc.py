"""Rank-N-Contrast: the vectorised loss against a literal triple loop of the official definition."""

from __future__ import annotations

import math

import pytest
import torch

from prism_rl.objectives import pairwise_distance, rnc_loss


def rnc_loop(z: torch.Tensor, mu: torch.Tensor, temperature: float) -> torch.Tensor:
    """Plain O(B^3) reference: mean over i and k != i of -log(exp(s_ik) / sum_{j != i, d_ij >= d_ik} exp(s_ij))."""
    b = z.shape[0]
    total = z.new_zeros(())
    for i in range(b):
        for k in range(b):
            if k == i:
                continue
            d_ik = abs(float(mu[i]) - float(mu[k]))
            s_ik = -torch.linalg.vector_norm(z[i] - z[k]) / temperature
            denom = z.new_zeros(())
            for j in range(b):
                if j != i and abs(float(mu[i]) - float(mu[j])) >= d_ik:
                    denom = denom + torch.exp(-torch.linalg.vector_norm(z[i] - z[j]) / temperature)
            total = total - torch.log(torch.exp(s_ik) / denom)
    return total / (b * (b - 1))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("temperature", [2.0, 0.5])
def test_matches_loop_with_ties(seed: int, temperature: float) -> None:
    g = torch.Generator().manual_seed(seed)
    b, d = 13, 5
    z = torch.randn(b, d, generator=g, dtype=torch.float64)
    # Labels on a coarse grid: many exact ties of |mu_i - mu_j| (including duplicated labels).
    mu = torch.randint(0, 5, (b,), generator=g).to(torch.float64) / 4.0
    assert len(set(mu.tolist())) < b
    expected = rnc_loop(z, mu, temperature)
    got = rnc_loss(z, mu, temperature=temperature)
    assert got.shape == ()
    torch.testing.assert_close(got, expected, rtol=1e-10, atol=1e-10)


def test_matches_loop_float32_continuous_labels() -> None:
    g = torch.Generator().manual_seed(7)
    z = torch.randn(20, 8, generator=g) * 3.0
    mu = torch.rand(20, generator=g)
    torch.testing.assert_close(rnc_loss(z, mu), rnc_loop(z.double(), mu.double(), 2.0).float(), rtol=1e-4, atol=1e-4)


def test_gradient_matches_loop() -> None:
    g = torch.Generator().manual_seed(3)
    z = torch.randn(9, 4, generator=g, dtype=torch.float64)
    mu = torch.tensor([0.0, 0.25, 0.25, 0.5, 1.0, 0.75, 0.5, 0.0, 0.25], dtype=torch.float64)
    z1 = z.clone().requires_grad_(True)
    z2 = z.clone().requires_grad_(True)
    rnc_loss(z1, mu).backward()
    rnc_loop(z2, mu, 2.0).backward()
    torch.testing.assert_close(z1.grad, z2.grad, rtol=1e-8, atol=1e-10)


def test_hand_computed_three_points() -> None:
    # z on a line at 0, 1, 3; labels 0, 0.1, 0.5; tau = 1.
    z = torch.tensor([[0.0], [1.0], [3.0]], dtype=torch.float64)
    mu = torch.tensor([0.0, 0.1, 0.5], dtype=torch.float64)
    # Anchor 0: k=1 (closest label) denominator {1, 2}; k=2 denominator {2} -> log 1 = 0.
    a0 = -(-1.0) + math.log(math.exp(-1.0) + math.exp(-3.0))
    # Anchor 1: label distances 0.1 (to 0), 0.4 (to 2). k=0 denom {0, 2}; k=2 denom {2}.
    a1 = -(-1.0) + math.log(math.exp(-1.0) + math.exp(-2.0))
    # Anchor 2: label distances 0.5 (to 0), 0.4 (to 1). k=1 denom {1, 0}; k=0 denom {0}.
    a2 = -(-2.0) + math.log(math.exp(-2.0) + math.exp(-3.0))
    expected = (a0 + a1 + a2) / 6.0
    assert rnc_loss(z, mu, temperature=1.0).item() == pytest.approx(expected, rel=1e-12)


def test_all_labels_tied_is_uniform_softmax() -> None:
    # With one tie group every denominator is the full row: loss = mean of -log softmax.
    g = torch.Generator().manual_seed(4)
    z = torch.randn(6, 3, generator=g, dtype=torch.float64)
    mu = torch.full((6,), 0.3, dtype=torch.float64)
    s = -torch.cdist(z, z) / 2.0
    s.fill_diagonal_(-math.inf)
    expected = -torch.log_softmax(s, dim=1)[~torch.eye(6, dtype=torch.bool)].mean()
    torch.testing.assert_close(rnc_loss(z, mu), expected)


def test_identical_embeddings_have_finite_gradients() -> None:
    g = torch.Generator().manual_seed(5)
    z = torch.randn(8, 16, generator=g)
    z[3] = z[1]  # two identical rows: zero distance off the diagonal
    z[6] = z[1]
    z.requires_grad_(True)
    mu = torch.rand(8, generator=g)
    loss = rnc_loss(z, mu)
    loss.backward()
    assert torch.isfinite(loss)
    assert torch.isfinite(z.grad).all()
    # A fully collapsed batch: every distance is zero.
    zc = torch.zeros(5, 4, requires_grad=True)
    rnc_loss(zc, torch.rand(5, generator=g)).backward()
    assert torch.isfinite(zc.grad).all()


def test_numerically_stable_for_far_apart_embeddings() -> None:
    # exp(-1e4) underflows: a naive ratio of exponentials gives nan/inf, log-sum-exp must not.
    z = torch.tensor([[0.0, 0.0], [1e4, 0.0], [0.0, 2e4], [3e4, 3e4]], requires_grad=True)
    mu = torch.tensor([0.1, 0.2, 0.6, 0.9])
    loss = rnc_loss(z, mu, temperature=0.1)
    loss.backward()
    assert torch.isfinite(loss) and loss.item() > 0
    assert torch.isfinite(z.grad).all()


def test_ordered_embedding_has_lower_loss_than_reversed() -> None:
    mu = torch.linspace(0.0, 1.0, 32)
    ordered = (mu * 10.0).unsqueeze(1)
    shuffled = ordered[torch.randperm(32, generator=torch.Generator().manual_seed(0))]
    assert rnc_loss(ordered, mu) < rnc_loss(shuffled, mu)


def test_pairwise_distance_is_exact() -> None:
    g = torch.Generator().manual_seed(6)
    z = torch.randn(10, 7, generator=g, dtype=torch.float64) + 100.0  # far from origin: centring matters
    d = pairwise_distance(z)
    ref = torch.cdist(z, z)
    off = ~torch.eye(10, dtype=torch.bool)
    torch.testing.assert_close(d[off], ref[off], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(
    "z, mu, tau, message",
    [
        (torch.zeros(4), torch.zeros(4), 2.0, "z must be a \\[B, D\\] tensor"),
        (torch.zeros(4, 2), torch.zeros(4, 1), 2.0, "mu must be a \\[B\\] tensor"),
        (torch.zeros(4, 2), torch.zeros(3), 2.0, "mu has 3 labels but z has 4 rows"),
        (torch.zeros(1, 2), torch.zeros(1), 2.0, "at least 2 samples"),
        (torch.zeros(4, 2), torch.zeros(4), 0.0, "temperature must be > 0"),
        (torch.zeros(4, 2, dtype=torch.long), torch.zeros(4), 2.0, "floating-point"),
    ],
)
def test_bad_input_raises(z, mu, tau, message) -> None:
    with pytest.raises(ValueError, match=message):
        rnc_loss(z, mu, temperature=tau)


def test_nan_label_raises() -> None:
    with pytest.raises(ValueError, match="mu must be finite"):
        rnc_loss(torch.zeros(3, 2), torch.tensor([0.1, float("nan"), 0.3]))
