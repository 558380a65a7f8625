"""The T4P baseline encoder: masking hides what it claims to, test-time training touches only the
actor tokens, the representation follows the actors (not the slots), and bad configs fail early."""

from __future__ import annotations

import math

import pytest
import torch

from prism_rl.models.t4p import T4PConfig, T4PEncoder, random_visibility

T, TF = 8, 3
TH = T - TF
TINY = dict(d_model=16, heads=2, layers=1, decoder_layers=1, ffn_dim=16, embed_hidden=16, forecast_hidden=16,
            T=T, future_frames=TF, ttt_steps=3)


def windows(scenes: int = 3, agents: int = 6, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Walkers on random straight lines; one slot padding, one slot seen only in the last frames."""
    g = torch.Generator().manual_seed(seed)
    start = torch.randn(scenes, agents, 1, 2, generator=g)
    vel = torch.randn(scenes, agents, 1, 2, generator=g) * 0.5
    pos = start + vel * 0.1 * torch.arange(T)[:, None]
    history = torch.cat([pos, vel.expand(-1, -1, T, -1)], -1)
    mask = torch.ones(scenes, agents, T, dtype=torch.bool)
    mask[:, -1] = False  # padding slot
    mask[:, -2, : T - 2] = False  # appeared two frames ago: no frame in the first T_h
    return history * mask[..., None], mask


def model(**kw) -> T4PEncoder:
    torch.manual_seed(0)
    return T4PEncoder(T4PConfig(**{**TINY, **kw})).eval()


# ----------------------------------------------------------------------------- masking
def test_random_visibility_shows_one_part_per_actor_at_the_ratio() -> None:
    has_hist = torch.ones(200, 9, dtype=torch.bool)
    has_hist[:, 0] = False
    has_fut = torch.ones(200, 9, dtype=torch.bool)
    has_fut[:, 1] = False
    g = torch.Generator().manual_seed(0)
    for ratio in (0.25, 0.5, 0.75):
        hist_vis, fut_vis = random_visibility(has_hist, has_fut, ratio, g)
        assert not (hist_vis & fut_vis).any()
        assert not (hist_vis & ~has_hist).any() and not (fut_vis & ~has_fut).any()
        eligible = 7  # slots 2..8 have both parts
        assert (fut_vis.sum(-1) == math.floor(eligible * (1 - ratio))).all()
        assert hist_vis[:, 1].all()  # no future: its history is shown
        assert not fut_vis[:, 0].any()  # no history: not eligible, nothing shown
        # every eligible slot is picked sometimes: the choice is random, not by slot
        assert fut_vis[:, 2:].any(0).all() and (~fut_vis[:, 2:]).any(0).all()


def _anchor_frames(mask: torch.Tensor) -> torch.Tensor:
    """``[M, A, T]``: each actor's anchor frame (its last valid history frame, or its first valid
    frame when it has no history), which T4P keeps visible in the positional embedding."""
    t = torch.arange(T)
    last = torch.where(mask[..., :TH], t[:TH], -1).amax(-1)
    first = torch.where(mask, t, T).amin(-1)
    anchor = torch.where(last >= 0, last, first)
    return t == anchor[..., None]


def test_hidden_parts_do_not_reach_the_reconstruction() -> None:
    """Changing what an MAE pass hides (histories of actors that show their future, futures of the
    others) leaves every output of that pass unchanged; changing what it shows changes them. The
    anchor frame stays visible, as in T4P, so it is not perturbed."""
    enc = model()
    history, mask = windows()
    has = mask.any(-1)
    hist_vis, fut_vis = random_visibility(has, has, 0.5, torch.Generator().manual_seed(1))
    assert hist_vis.any() and fut_vis.any()
    out = enc.mae_reconstruct(history, mask, hist_vis, fut_vis)

    noise = torch.randn_like(history) * 3.0
    in_hist = torch.arange(T) < TH
    free = ~_anchor_frames(mask)  # [M, A, T]
    hidden = free & torch.where(in_hist, ~hist_vis[..., None], ~fut_vis[..., None])
    noisy = torch.where(hidden[..., None], history + noise, history)
    assert hidden[mask].any()
    torch.testing.assert_close(enc.mae_reconstruct(noisy, mask, hist_vis, fut_vis), out, rtol=0, atol=0)

    shown = free & torch.where(in_hist, hist_vis[..., None], fut_vis[..., None])
    for part in (in_hist, ~in_hist):  # a shown history, then a shown future, changes the outputs
        changed = torch.where((shown & part)[..., None], history + noise, history)
        assert not torch.allclose(enc.mae_reconstruct(changed, mask, hist_vis, fut_vis), out)

    with pytest.raises(ValueError, match="not both"):
        enc.mae_reconstruct(history, mask, has, has)


def test_forecast_and_representation_never_see_the_future() -> None:
    enc = model()
    history, mask = windows()
    fc = enc.forecast(history, mask)
    later = history.clone()
    later[..., TH:, :] += 5.0
    torch.testing.assert_close(enc.forecast(later, mask), fc, rtol=0, atol=0)
    # the representation reads the latest T_h frames only: the oldest T_f frames do not matter
    z = enc.encode(history, mask)
    older = history.clone()
    older[..., :TF, :] += 5.0
    torch.testing.assert_close(enc.encode(older, mask), z, rtol=0, atol=0)


# ----------------------------------------------------------------------------- test-time training
def test_test_time_training_changes_only_the_actor_tokens() -> None:
    enc = model()
    history, mask = windows()
    before = {k: v.clone() for k, v in enc.state_dict().items()}
    start = enc.initial_tokens(history)
    assert start.shape == (3, 6, 16)
    with torch.no_grad():  # as StyleEncoder calls it
        tokens = enc.adapt(history, mask)
        z = enc(history, mask)
    for k, v in enc.state_dict().items():
        assert torch.equal(v, before[k]), k
    assert all(p.grad is None for p in enc.parameters())
    present = mask[..., :TH].any(-1) | mask[..., TH:].any(-1)
    moved = (tokens - start).abs().amax(-1)
    assert (moved[present] > 0).all()  # every present actor's token moved
    assert torch.equal(tokens[~present], start[~present])  # padding gets no gradient
    # the tokens lower the window's own pretext loss, and forward uses them
    assert (enc.window_loss(history, mask, tokens)["objective"] < enc.window_loss(history, mask)["objective"]).all()
    torch.testing.assert_close(z, enc.encode(history, mask, tokens))
    assert not torch.allclose(z, enc.encode(history, mask))
    # with frozen weights (requires_grad False, as load_encoder returns it) the same tokens come out
    enc.requires_grad_(False)
    torch.testing.assert_close(enc.adapt(history, mask), tokens)
    # carried memory: starting from the adapted tokens continues the adaptation
    assert not torch.allclose(enc.adapt(history, mask, tokens=tokens), tokens)


def test_adapted_representation_of_a_scene_does_not_depend_on_its_batch() -> None:
    enc = model()
    history, mask = windows(4)
    together = enc(history, mask)
    alone = torch.stack([enc(history[i : i + 1], mask[i : i + 1])[0] for i in range(4)])
    torch.testing.assert_close(together, alone, rtol=1e-4, atol=1e-5)


# ----------------------------------------------------------------------------- slot order
@pytest.mark.parametrize("ttt_steps", [0, 3])
def test_representation_is_invariant_to_slot_order(ttt_steps: int) -> None:
    enc = model(ttt_steps=ttt_steps)
    history, mask = windows()
    z = enc(history, mask)
    assert z.shape == (3, 6, 16)
    assert torch.equal(z[:, -1], torch.zeros(3, 16))  # padding slot
    for seed in range(3):
        perm = torch.randperm(6, generator=torch.Generator().manual_seed(seed))
        torch.testing.assert_close(enc(history[:, perm], mask[:, perm]), z[:, perm], rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(enc.reconstruct_window(history[:, perm], mask[:, perm]),
                                   enc.reconstruct_window(history, mask)[:, perm], rtol=1e-4, atol=1e-5)


def test_batch_shapes_and_input_errors() -> None:
    enc = model()
    history, mask = windows()
    z = enc(history.reshape(3, 1, 6, T, 4), mask.reshape(3, 1, 6, T))
    assert z.shape == (3, 1, 6, 16)
    assert enc.reconstruct_window(history, mask).shape == (3, 6, T, 2)
    assert enc.forecast(history, mask).shape == (3, 6, TF, 2)
    with pytest.raises(ValueError, match=r"history must have shape \[\*, A, T=8, 4\]"):
        enc(history[..., :5, :], mask[..., :5])
    with pytest.raises(ValueError, match="mask must have shape"):
        enc(history, mask[..., :1])
    with pytest.raises(ValueError, match="tokens must be"):
        enc.adapt(history, mask, tokens=torch.zeros(3, 6, 4))


def test_pretext_loss_trains_the_network() -> None:
    enc = model().train()
    history, mask = windows(8)
    g = torch.Generator().manual_seed(0)
    opt = torch.optim.Adam(enc.parameters(), lr=3e-3)
    with torch.no_grad():
        first = float(enc.window_loss(history, mask)["objective"].mean())
    for _ in range(60):
        loss, terms = enc.pretext_loss(history, mask, g)
        assert set(terms) == {"forecast", "history", "future", "objective"}
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        assert float(enc.window_loss(history, mask)["objective"].mean()) < 0.7 * first


# ----------------------------------------------------------------------------- config
@pytest.mark.parametrize("ratio", [0.0, 1.0, 1.5, -0.2])
def test_mask_ratio_outside_open_unit_interval_is_refused(ratio: float) -> None:
    with pytest.raises(ValueError, match=r"mask_ratio=.* must be in \(0, 1\)"):
        T4PConfig(mask_ratio=ratio)


@pytest.mark.parametrize("field, value, message", [
    ("future_frames", 30, "future_frames=30 must be < T=30"),
    ("heads", 3, r"heads \(3\) must divide d_model \(64\)"),
    ("ttt_steps", -1, "ttt_steps must be an int >= 0"),
    ("ttt_lr", 0.0, "ttt_lr=0.0 must be > 0"),
    ("in_features", 2, "in_features must be 4"),
    ("history_weight", -1.0, "history_weight=-1.0 must be >= 0"),
])
def test_config_errors_name_the_field(field: str, value, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        T4PConfig(**{field: value})
