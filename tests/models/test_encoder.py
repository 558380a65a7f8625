"""PrismEncoder: shapes, masking semantics against a per-target reference, invariances, errors."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from prism_rl.models import PrismEncoder, PrismEncoderConfig

SMALL = dict(d_model=16, heads=2, layers=2, D=8, T=6, ffn_dim=32, head_hidden=16, dropout=0.0)


def inputs(batch=(3,), agents=5, T=6, p_valid=0.7, seed=0):
    g = torch.Generator().manual_seed(seed)
    history = torch.randn(*batch, agents, T, 4, generator=g)
    mask = torch.rand(*batch, agents, T, generator=g) < p_valid
    return history, mask


# --------------------------------------------------------------- a per-target reference
def _ref_attention(mod, query, keys):
    """Plain multi-head attention of ``query`` [L, d] over ``keys`` [S, d]; no keys -> 0."""
    length, d = query.shape
    if keys.shape[0] == 0:
        return torch.zeros_like(query)
    h, dh = mod.heads, d // mod.heads
    q = mod.q_proj(query).view(length, h, dh).transpose(0, 1)
    kv = mod.kv_proj(keys).view(keys.shape[0], 2, h, dh)
    k, v = kv[:, 0].transpose(0, 1), kv[:, 1].transpose(0, 1)
    att = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(dh), dim=-1)
    return mod.out_proj((att @ v).transpose(0, 1).reshape(length, d))


def reference_z(enc: PrismEncoder, history: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """z ``[A, D]`` of one env, computed target by target with an explicit context list."""
    a, t, _ = history.shape
    tokens = enc.embed(history * mask[..., None]) + enc.positional_encoding
    out = torch.zeros(a, enc.out_dim)
    for i in range(a):
        if not mask[i].any():
            continue  # padding slot: z = 0
        context = torch.cat([tokens[j][mask[j]] for j in range(a) if j != i])  # others' valid frames
        x = tokens[i]
        for block in enc.blocks:
            def sub(x, n, fn):
                if block.norm_first:
                    return x + fn(block.norms[n](x))
                return block.norms[n](x + fn(x))
            x = sub(x, 0, lambda y: _ref_attention(block.self_attn, y, y[mask[i]]))
            x = sub(x, 1, lambda y: _ref_attention(block.cross_attn, y, context))
            x = sub(x, 2, block.ffn)
        out[i] = enc.head(x[mask[i]].mean(0))
    return out


@pytest.mark.parametrize("norm_first", [False, True])
def test_matches_the_per_target_reference(norm_first):
    enc = PrismEncoder(**SMALL, norm_first=norm_first).eval()
    history, mask = inputs(batch=(3,), agents=5)
    mask[0, 2:] = False  # env 0: two agents, three padding slots
    mask[1, 1:] = False  # env 1: a target alone (no context)
    mask[2, 3, :4] = False  # env 2: an agent with a partial history
    with torch.no_grad():
        z = enc(history, mask)
        for m in range(3):
            torch.testing.assert_close(z[m], reference_z(enc, history[m], mask[m]), atol=1e-5, rtol=1e-4)


def test_shapes_out_dim_and_batch_shapes():
    enc = PrismEncoder(**SMALL).eval()
    assert enc.out_dim == 8 and PrismEncoder().out_dim == 128
    for batch in [(), (4,), (2, 3)]:
        history, mask = inputs(batch=batch)
        assert enc(history, mask).shape == (*batch, 5, 8)
    z = enc(*inputs())
    assert enc.reconstruct(z).shape == (3, 5, 6, 4)
    mu = enc.regress(z)
    assert mu.shape == (3, 5) and ((mu > 0) & (mu < 1)).all()


def test_invalid_frames_and_padding_slots_carry_no_information():
    enc = PrismEncoder(**SMALL).eval()
    history, mask = inputs(agents=4)
    mask[:, 3] = False  # slot 3 is padding
    noisy = history.clone()
    noisy[~mask] = 1e3 * torch.randn(int((~mask).sum()), 4)
    with torch.no_grad():
        z, z_noisy = enc(history, mask), enc(noisy, mask)
        # appending more empty slots changes nothing either
        wide = enc(torch.cat((history, torch.randn(3, 2, 6, 4)), 1),
                   torch.cat((mask, torch.zeros(3, 2, 6, dtype=torch.bool)), 1))
    torch.testing.assert_close(z, z_noisy)
    torch.testing.assert_close(wide[:, :4], z, atol=1e-5, rtol=1e-5)
    assert (z[:, 3] == 0).all() and (wide[:, 4:] == 0).all()


def test_permuting_agents_permutes_z():
    enc = PrismEncoder(**SMALL).eval()
    history, mask = inputs(agents=5)
    perm = torch.tensor([3, 0, 4, 1, 2])
    with torch.no_grad():
        torch.testing.assert_close(enc(history[:, perm], mask[:, perm]), enc(history, mask)[:, perm],
                                   atol=1e-5, rtol=1e-5)


def test_context_excludes_the_target_and_includes_others():
    enc = PrismEncoder(**SMALL).eval()
    history, mask = inputs(batch=(1,), agents=3, p_valid=1.1)
    with torch.no_grad():
        z = enc(history, mask)
        other = history.clone()
        other[0, 1] += 1.0
        z_other = enc(other, mask)
        # target 0 alone vs. target 0 next to a copy of itself: the copy is context, not "self"
        alone_mask = mask.clone()
        alone_mask[0, 1:] = False
        twin = history.clone()
        twin[0, 1] = history[0, 0]
        twin_mask = alone_mask.clone()
        twin_mask[0, 1] = True
        z_alone, z_twin = enc(history, alone_mask), enc(twin, twin_mask)
    assert not torch.allclose(z[0, 0], z_other[0, 0])  # others' motion matters
    assert not torch.allclose(z_alone[0, 0], z_twin[0, 0])
    torch.testing.assert_close(z_twin[0, 0], z_twin[0, 1])  # symmetric pair


def test_lonely_target_and_empty_env_give_finite_values_and_gradients():
    enc = PrismEncoder(**{**SMALL, "dropout": 0.1}).train()
    history, mask = inputs(batch=(3,), agents=4)
    mask[0, 1:] = False  # alone
    mask[1] = False  # empty env
    mask[2, 0, :5] = False  # a single valid frame
    z = enc(history, mask)
    assert torch.isfinite(z).all() and (z[1] == 0).all()
    (z.square().sum() + enc.reconstruct(z).square().sum() + enc.regress(z).sum()).backward()
    grads = [p.grad for p in enc.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)
    assert enc(history, torch.zeros_like(mask)).abs().sum() == 0


def test_eval_is_deterministic_and_dropout_only_in_training():
    enc = PrismEncoder(**{**SMALL, "dropout": 0.5})
    history, mask = inputs()
    enc.eval()
    with torch.no_grad():
        torch.testing.assert_close(enc(history, mask), enc(history, mask))
    enc.train()
    assert not torch.allclose(enc(history, mask), enc(history, mask))


def test_reconstruct_regress_accept_any_leading_shape():
    enc = PrismEncoder(**SMALL)
    z = torch.randn(7, 8)
    assert enc.reconstruct(z).shape == (7, 6, 4) and enc.regress(z).shape == (7,)
    assert F.mse_loss(enc.reconstruct(z), torch.zeros(7, 6, 4)).ndim == 0


def test_config_override_and_validation():
    cfg = PrismEncoderConfig(d_model=32, heads=4)
    assert PrismEncoder(cfg, D=16).config == PrismEncoderConfig(d_model=32, heads=4, D=16)
    for field, value, pattern in [
        ("T", 0, r"PrismEncoderConfig.T must be an int >= 1, got 0"),
        ("D", 2.5, r"PrismEncoderConfig.D=2.5 must be an integer"),
        ("pe_base", float("inf"), r"PrismEncoderConfig.pe_base=inf must be finite"),
        ("norm_first", "yes", r"PrismEncoderConfig.norm_first='yes' must be true or false"),
        ("heads", 3, r"heads \(3\) must divide d_model \(64\)"),
        ("dropout", 1.0, r"dropout must be in \[0, 1\), got 1.0"),
        ("layers", True, r"PrismEncoderConfig.layers=True must be an integer"),
    ]:
        with pytest.raises(ValueError, match=pattern):
            PrismEncoderConfig(**{field: value})


def test_wrong_input_shapes_are_reported():
    enc = PrismEncoder(**SMALL)
    with pytest.raises(ValueError, match=r"history must have shape \[\*, A, T=6, 4\], got \[2, 5, 7, 4\]"):
        enc(torch.zeros(2, 5, 7, 4), torch.ones(2, 5, 7, dtype=torch.bool))
    with pytest.raises(ValueError, match=r"mask must have shape \[2, 5, 6\]"):
        enc(torch.zeros(2, 5, 6, 4), torch.ones(2, 5, dtype=torch.bool))


def test_targets_compute_only_the_requested_slots():
    enc = PrismEncoder(**SMALL).eval()
    history, mask = inputs(batch=(4,), agents=6)
    targets = torch.rand(4, 6) < 0.5
    targets[0] = False  # an env without targets
    with torch.no_grad():
        full, some = enc(history, mask), enc(history, mask, targets)
    wanted = targets & mask.any(-1)
    torch.testing.assert_close(some[wanted], full[wanted], atol=1e-5, rtol=1e-5)
    assert (some[~wanted] == 0).all()
    with pytest.raises(ValueError, match=r"targets must have shape \[4, 6\]"):
        enc(history, mask, targets[:, :3])
