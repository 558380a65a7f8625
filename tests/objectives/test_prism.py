"""The weighted PRISM objective: switches, weights, probe heads and errors."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from prism_rl.objectives import PrismLoss, PrismLossConfig, rnc_loss


def _batch(seed: int = 0, b: int = 10, t: int = 6):
    g = torch.Generator().manual_seed(seed)
    z = torch.randn(b, 4, generator=g)
    mu = torch.rand(b, generator=g)
    target = torch.randn(b, t, 4, generator=g)
    recon = torch.randn(b, t, 4, generator=g)
    mu_hat = torch.rand(b, generator=g)
    return z, mu, target, recon, mu_hat


def test_full_model_is_paper_weighted_sum() -> None:
    z, mu, target, recon, mu_hat = _batch()
    total, terms = PrismLoss()(z, mu, target=target, recon=recon, mu_hat=mu_hat)
    recon_v = ((recon - target) ** 2).mean()
    rnc_v = rnc_loss(z, mu, temperature=2.0)
    reg_v = ((mu_hat - mu) ** 2).mean()
    torch.testing.assert_close(terms["recon"], recon_v)
    torch.testing.assert_close(terms["rnc"], rnc_v)
    torch.testing.assert_close(terms["reg"], reg_v)
    torch.testing.assert_close(total, 1.0 * recon_v + 1.0 * rnc_v + 0.1 * reg_v)
    torch.testing.assert_close(terms["objective"], total)


def test_weights_and_temperature_are_configurable() -> None:
    z, mu, target, recon, mu_hat = _batch(1)
    cfg = PrismLossConfig(recon_weight=0.5, rnc_weight=2.0, reg_weight=3.0, temperature=0.7)
    total, terms = PrismLoss(cfg)(z, mu, target=target, recon=recon, mu_hat=mu_hat)
    torch.testing.assert_close(terms["rnc"], rnc_loss(z, mu, temperature=0.7))
    torch.testing.assert_close(total, 0.5 * terms["recon"] + 2.0 * terms["rnc"] + 3.0 * terms["reg"])


def test_disabled_term_not_in_objective_and_not_required() -> None:
    z, mu, target, recon, mu_hat = _batch(2)
    cfg = PrismLossConfig(use_recon=False, use_reg=False, probe_disabled_heads=False)
    total, terms = PrismLoss(cfg)(z, mu)
    assert set(terms) == {"rnc", "objective", "total"}
    torch.testing.assert_close(total, rnc_loss(z, mu))


def test_frame_mask_restricts_reconstruction() -> None:
    z, mu, target, recon, mu_hat = _batch(3)
    mask = torch.zeros(10, 6, dtype=torch.bool)
    mask[:, 3:] = True
    recon_masked = recon.clone()
    recon_masked[:, :3] = 1e6  # invalid frames must not count
    _, terms = PrismLoss(PrismLossConfig(use_rnc=False))(
        z, mu, target=target, recon=recon_masked, mu_hat=mu_hat, frame_mask=mask
    )
    torch.testing.assert_close(terms["recon"], ((recon[:, 3:] - target[:, 3:]) ** 2).mean())


def test_probe_head_trains_but_never_reaches_encoder() -> None:
    torch.manual_seed(0)
    encoder = nn.Linear(3, 4)
    regressor = nn.Linear(4, 1)
    x, mu = torch.randn(12, 3), torch.rand(12)
    loss = PrismLoss(PrismLossConfig(use_reg=False, use_recon=False))  # RnC only, probed Reg
    z = encoder(x)
    head_in = loss.head_input(z, "reg")
    assert head_in is not None and not head_in.requires_grad
    total, terms = loss(z, mu, mu_hat=regressor(head_in).squeeze(-1))
    assert "reg" in terms
    torch.testing.assert_close(terms["objective"], terms["rnc"])
    torch.testing.assert_close(total, terms["rnc"] + terms["reg"])
    # The encoder's gradient equals that of RnC alone.
    total.backward()
    g_total = encoder.weight.grad.clone()
    encoder.zero_grad()
    rnc_loss(encoder(x), mu).backward()
    torch.testing.assert_close(g_total, encoder.weight.grad)
    assert regressor.weight.grad is not None and regressor.weight.grad.abs().sum() > 0


def test_head_input_without_probe_is_none() -> None:
    loss = PrismLoss(PrismLossConfig(use_recon=False, probe_disabled_heads=False))
    z = torch.randn(3, 2)
    assert loss.head_input(z, "recon") is None
    assert loss.head_input(z, "reg") is z
    with pytest.raises(KeyError, match="'recon' or 'reg'"):
        loss.head_input(z, "rnc")


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(use_recon=False, use_rnc=False, use_reg=False), "at least one of use_recon"),
        (dict(reg_weight=-1.0), "reg_weight must be >= 0"),
        (dict(temperature=0.0), "temperature must be > 0"),
    ],
)
def test_bad_config(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        PrismLossConfig(**kwargs)


def test_missing_inputs_raise() -> None:
    z, mu, target, recon, mu_hat = _batch(4)
    with pytest.raises(ValueError, match="use_recon=True needs both target and recon"):
        PrismLoss()(z, mu, mu_hat=mu_hat)
    with pytest.raises(ValueError, match="use_reg=True needs mu_hat"):
        PrismLoss()(z, mu, target=target, recon=recon)
    with pytest.raises(ValueError, match="does not match target shape"):
        PrismLoss()(z, mu, target=target, recon=recon[:, :2], mu_hat=mu_hat)
    with pytest.raises(KeyError, match="valid terms: recon, rnc, reg"):
        PrismLossConfig().enabled("foo")
