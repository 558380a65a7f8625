"""StyleConfidence: EWMA numbers against hand computation, holding, resets, slot re-use, errors."""

from __future__ import annotations

import math

import pytest
import torch
from torchrl.envs import Compose, TransformedEnv
from transforms_helpers import partial_reset, run
from transforms_toy_envs import LineCrowdEnv, ScriptedEncoder, ScriptedEnv

from prism_rl.keys import PRISM_ALPHA, PRISM_Z
from prism_rl.transforms import StyleConfidence, StyleEncoder, TrajectoryHistory

Z, ALPHA = PRISM_Z, PRISM_ALPHA


def make_env(values, T=2, every=2, batch=(1,), frames=20, valid=None, ids=None, **conf_kw):
    pos = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]).expand(frames, *batch, 3, 2).clone()
    history = TrajectoryHistory(T, velocity_key=None, id_key=None if ids is None else ("agents", "id"))
    style = StyleEncoder(ScriptedEncoder(out_dim=2, values=values), every=every)
    return TransformedEnv(ScriptedEnv(pos, valid, ids), Compose(history, style, StyleConfidence(**conf_kw)))


def test_ewma_matches_hand_computed_values():
    # fresh estimates zhat = 2, 1, 4 (times ones(2)) at k = 1, 3, 5 (T = 2, every = 2)
    frames = run(make_env([2.0, 1.0, 4.0]), 6)
    z = [f[Z][0, 1, 0].item() for f in frames]
    alpha = [f[ALPHA][0, 1].item() for f in frames]
    # k=1: sigma2 = 0.1 * ||(2, 2) - 0||^2 = 0.8,                  z = 0.1 * 2 = 0.2
    # k=3: sigma2 = 0.9 * 0.8 + 0.1 * 2 * (1 - 0.2)^2 = 0.848,    z = 0.9 * 0.2 + 0.1 = 0.28
    # k=5: sigma2 = 0.9 * 0.848 + 0.1 * 2 * (4 - 0.28)^2 = 3.53088, z = 0.9 * 0.28 + 0.4 = 0.652
    expected_z = [0.0, 0.2, 0.2, 0.28, 0.28, 0.652, 0.652]
    expected_sigma2 = [None, 0.8, 0.8, 0.848, 0.848, 3.53088, 3.53088]
    assert z == pytest.approx(expected_z, abs=1e-6)
    assert alpha[0] == 0.0  # before the first estimate
    for a, s2 in zip(alpha[1:], expected_sigma2[1:]):
        assert a == pytest.approx(math.exp(-s2 / 2.0), rel=1e-5)
    assert frames[5][Z][0, 1].tolist() == pytest.approx([0.652, 0.652], abs=1e-6)


def test_gamma_sets_the_kernel_width():
    frames = run(make_env([2.0], gamma=2.0), 1)
    assert frames[1][ALPHA][0, 1].item() == pytest.approx(math.exp(-0.8 / 8.0), rel=1e-5)


def test_beta_one_tracks_the_raw_estimate():
    frames = run(make_env([2.0, 5.0], beta=1.0), 3)
    assert frames[3][Z][0, 1, 0].item() == pytest.approx(5.0)
    # sigma2 = ||zhat - z_prev||^2 = 2 * 3^2
    assert frames[3][ALPHA][0, 1].item() == pytest.approx(math.exp(-9.0), rel=1e-4)


def test_reset_clears_only_the_reset_envs():
    env = make_env([2.0] * 10, batch=(2,))
    frames = run(env, 3)
    assert (frames[3][ALPHA][..., 1:] > 0).all() and (frames[3][ALPHA][..., 0] == 0).all()
    td = partial_reset(env, frames[3], [False, True])
    assert (td[ALPHA][1] == 0).all() and (td[Z][1] == 0).all()
    torch.testing.assert_close(td[ALPHA][0], frames[3][ALPHA][0])
    torch.testing.assert_close(td[Z][0], frames[3][Z][0])


def test_slot_reuse_restarts_the_target():
    ids = torch.tensor([[0, 1, 2]] * 4 + [[0, 7, 2]] * 6)[:, None]  # slot 1: a new agent at frame 4
    frames = run(make_env([2.0] * 10, every=1, frames=10, ids=ids), 6)
    assert frames[3][ALPHA][0, 1] > 0
    assert frames[4][ALPHA][0, 1] == 0 and (frames[4][Z][0, 1] == 0).all()
    assert frames[4][ALPHA][0, 2] > 0  # the other target is untouched
    # the new agent's first estimate starts from z = 0 again (k = 5: 2 frames of the new agent)
    assert frames[5][Z][0, 1, 0].item() == pytest.approx(0.2)
    assert frames[5][ALPHA][0, 1].item() == pytest.approx(math.exp(-0.4), rel=1e-5)


def test_outputs_edited_in_place_do_not_touch_the_state():
    env = make_env([2.0] * 10)
    frames = run(env, 3)  # estimates at k = 1, 3; k = 4 holds them
    before = frames[3][Z].clone()
    frames[3][Z].mul_(0.0)
    frames[3][ALPHA].mul_(0.0)
    frames[3]["prism", "z_raw"].mul_(0.0)
    history_before = frames[3]["prism", "history"].clone()
    frames[3]["prism", "history_mask"].fill_(False)
    frames[3]["prism", "history"].fill_(7.0)
    nxt = env.rand_step(frames[3])["next"]
    assert nxt["prism", "history_mask"].all()
    torch.testing.assert_close(nxt["prism", "history"], history_before)  # nobody moves
    torch.testing.assert_close(nxt[Z], before)
    assert (nxt[ALPHA][0, 1:] > 0).all() and (nxt["prism", "z_raw"][0, 1:] == 2.0).all()


def test_specs_bound_alpha():
    env = TransformedEnv(LineCrowdEnv((2,), 3), Compose(
        TrajectoryHistory(3), StyleEncoder(ScriptedEncoder(4)), StyleConfidence()))
    spec = env.observation_spec
    assert spec[ALPHA].shape == (2, 3) and spec[Z].shape == (2, 3, 4)
    assert spec[ALPHA].space.low.min() == 0 and spec[ALPHA].space.high.max() == 1


@pytest.mark.parametrize("beta", [0.0, -0.1, 1.5, "x"])
def test_bad_beta(beta):
    with pytest.raises(ValueError, match=r"StyleConfidence: beta must be .*\(0, 1\]"):
        StyleConfidence(beta=beta)


@pytest.mark.parametrize("gamma", [0.0, -1.0])
def test_bad_gamma(gamma):
    with pytest.raises(ValueError, match=r"StyleConfidence: gamma must be a finite number > 0"):
        StyleConfidence(gamma=gamma)


def test_missing_z_raw_names_the_key():
    env = TransformedEnv(LineCrowdEnv((2,), 3), StyleConfidence())
    with pytest.raises(KeyError, match=r'z_raw_key=\("prism", "z_raw"\) is not in the env'):
        env.observation_spec
