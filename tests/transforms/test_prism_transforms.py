"""The three transforms together: specs, foreign envs, batched envs, Compose, CrowdNavEnv."""

from __future__ import annotations

import functools

import pytest
import torch
from torchrl.envs import Compose, InitTracker, ParallelEnv, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs
from transforms_toy_envs import LineCrowdEnv, ScriptedEncoder

from prism_rl import keys
from prism_rl.models import PrismEncoder
from prism_rl.transforms import StyleConfidence, StyleEncoder, TrajectoryHistory, prism_transforms

OUT = (keys.PRISM_HISTORY, keys.PRISM_HISTORY_MASK, keys.PRISM_Z_RAW, keys.PRISM_FRESH,
       keys.PRISM_Z, keys.PRISM_ALPHA)


def small_encoder(T=6):
    return PrismEncoder(d_model=16, heads=2, T=T, D=8, ffn_dim=32, head_hidden=16)


def foreign_env(batch=(2, 3)):
    """Other key names, a 2-D batch, no velocity and no id key, robot in slot 2."""
    return LineCrowdEnv(batch, 4, num_valid=3, episode_len=9, position_key=("crowd", "xy"),
                        velocity_key=None, valid_key=("crowd", "alive"), id_key=None, seed=5)


def foreign_transforms(T=6):
    return prism_transforms(small_encoder(T), every=2, gate_radius=10.0,
                            position_key=("crowd", "xy"), valid_key=("crowd", "alive"),
                            velocity_key=None, id_key=None, robot_index=2)


def test_helper_builds_the_three_in_order_with_the_encoders_T():
    t = prism_transforms(small_encoder(T=6), every=3, gate_radius=1.0, beta=0.5, gamma=2.0)
    assert [type(x) for x in t] == [TrajectoryHistory, StyleEncoder, StyleConfidence]
    assert (t[0].T, t[1].every, t[1].gate_radius, t[2].beta, t[2].gamma) == (6, 3, 1.0, 0.5, 2.0)
    with pytest.raises(ValueError, match=r"T=5 disagrees with the encoder's T=6"):
        prism_transforms(small_encoder(T=6), T=5)
    assert prism_transforms(ScriptedEncoder())[0].T == 30


def test_check_env_specs_on_a_crowd_env():
    env = TransformedEnv(LineCrowdEnv((4,), 5, num_valid=4, episode_len=torch.tensor([7, 9, 11, 13]),
                                      respawn_every=5), prism_transforms(small_encoder(), every=2))
    check_env_specs(env, seed=0)
    td = env.rollout(20, break_when_any_done=False)
    assert td["next", keys.PRISM_Z].shape == (4, 20, 5, 8)
    alpha = td["next", keys.PRISM_ALPHA]
    assert ((alpha >= 0) & (alpha <= 1)).all() and (alpha > 0).any()
    assert torch.isfinite(td["next", keys.PRISM_Z]).all()


def test_foreign_env_other_keys_batch_shape_no_velocity():
    env = TransformedEnv(foreign_env(), foreign_transforms())
    check_env_specs(env, seed=0)
    td = env.rollout(12, break_when_any_done=False)
    assert td["next", keys.PRISM_HISTORY].shape == (2, 3, 12, 4, 6, 4)
    assert td["next", keys.PRISM_ALPHA].shape == (2, 3, 12, 4)
    # the robot (slot 2) sits at the local origin on the window's first frame
    last = td["next"][:, :, 8]
    first_valid = last[keys.PRISM_HISTORY_MASK][..., 2, :].to(torch.int8).argmax(-1)
    robot_first = last[keys.PRISM_HISTORY][..., 2, :, :2].gather(
        -2, first_valid[..., None, None].expand(2, 3, 1, 2))
    torch.testing.assert_close(robot_first, torch.zeros(2, 3, 1, 2))
    assert (td["next", keys.PRISM_FRESH][..., 3] == 0).all()  # padding slot never estimated
    assert (td["next", keys.PRISM_ALPHA] > 0).any()


def test_unbatched_env():
    env = TransformedEnv(LineCrowdEnv((), 3, episode_len=8), prism_transforms(small_encoder(), every=2))
    check_env_specs(env, seed=0)
    assert env.rollout(10, break_when_any_done=False)["next", keys.PRISM_Z].shape == (10, 3, 8)


def test_after_other_transforms_in_a_compose():
    t = Compose(StepCounter(max_steps=7), InitTracker(), *prism_transforms(small_encoder(), every=2))
    env = TransformedEnv(LineCrowdEnv((2,), 3, episode_len=100), t)
    check_env_specs(env, seed=0)
    td = env.rollout(10, break_when_any_done=False)
    # StepCounter truncates after 7 steps: the history restarts with the episode
    counts = td["next", keys.PRISM_HISTORY_MASK][:, :, 0].sum(-1)
    assert counts[0].tolist() == [2, 3, 4, 5, 6, 6, 6, 2, 3, 4]


def make_transformed_crowd(seed):
    env = LineCrowdEnv((2,), 3, episode_len=torch.tensor([5, 8]), seed=seed)
    return TransformedEnv(env, prism_transforms(small_encoder(), every=2))


def test_serial_env_inside_and_outside_agree():
    torch.manual_seed(0)
    encoder = small_encoder()
    inside = SerialEnv(2, functools.partial(
        lambda e: TransformedEnv(LineCrowdEnv((2,), 3, episode_len=torch.tensor([5, 8]), seed=1),
                                 prism_transforms(e, every=2)), encoder))
    outside = TransformedEnv(
        SerialEnv(2, functools.partial(LineCrowdEnv, (2,), 3, episode_len=torch.tensor([5, 8]), seed=1)),
        prism_transforms(encoder, every=2))
    check_env_specs(inside, seed=0)
    check_env_specs(outside, seed=0)
    action = torch.zeros(2, 2, 1)
    inside.set_seed(0)
    outside.set_seed(0)
    a, b = inside.reset(), outside.reset()
    for _ in range(12):
        a = inside.step_and_maybe_reset(a.set("action", action))[1]
        b = outside.step_and_maybe_reset(b.set("action", action))[1]
        for key in OUT:
            torch.testing.assert_close(a[key], b[key], atol=1e-5, rtol=1e-5)
    assert a[keys.PRISM_HISTORY].shape == (2, 2, 3, 6, 4)


def test_parallel_env():
    env = ParallelEnv(2, functools.partial(make_transformed_crowd, 3), mp_start_method="fork")
    try:
        check_env_specs(env, seed=0)
        td = env.rollout(10, break_when_any_done=False)
        assert td["next", keys.PRISM_Z].shape == (2, 2, 10, 3, 8)  # [worker, env, step, A, D]
        # sub-env 0 (episodes of 5 steps): the policy sees the reset frame alone after each reset
        seen = td[keys.PRISM_HISTORY_MASK][:, 0, :, 0].sum(-1)
        assert seen[0].tolist() == [1, 2, 3, 4, 5, 1, 2, 3, 4, 5]
        assert td["next", keys.PRISM_HISTORY_MASK][0, 0, 4, 0].sum() == 6  # the terminal frame
    finally:
        env.close()


def test_check_env_specs_on_crowd_nav_env():
    crowd_nav = pytest.importorskip("prism_rl.envs.crowd_nav")
    env = crowd_nav.CrowdNavEnv(num_envs=2, setting="train", seed=0)
    env = TransformedEnv(env, prism_transforms(PrismEncoder(d_model=16, heads=2), every=10))
    try:
        check_env_specs(env, seed=0)
        td = env.rollout(35, break_when_any_done=False)
        a = env.observation_spec[keys.AGENTS_POSITION].shape[-2]
        assert td["next", keys.PRISM_Z].shape == (2, 35, a, 128)
        fresh = td["next", keys.PRISM_FRESH]
        # rollout index i holds step i + 1: 30 frames (reset + 29 steps) first exist at index 28
        assert not fresh[:, :28].any() and fresh[:, 28].any()
    finally:
        env.close()


def test_observed_validity_keeps_only_what_the_robot_saw():
    """``valid_key=("agents", "observed")``: a history frame exists only where the robot saw the human."""
    crowd_nav = pytest.importorskip("prism_rl.envs.crowd_nav")
    env = crowd_nav.CrowdNavEnv(num_envs=3, setting="more_constrained", seed=1)
    encoder = PrismEncoder(d_model=16, heads=2)
    # a YAML list reads as the nested key
    env = TransformedEnv(env, prism_transforms(encoder, every=5, valid_key=["agents", "observed"]))
    try:
        check_env_specs(env, seed=0)
        td = env.rollout(40, break_when_any_done=False)["next"]
        current = td[keys.PRISM_HISTORY_MASK][..., -1]
        assert torch.equal(current, td[keys.AGENTS_OBSERVED])
        hidden = td[keys.AGENTS_VALID] & ~td[keys.AGENTS_OBSERVED]
        assert hidden.any(), "the scenario has occluded humans"
        assert not current[hidden].any()
    finally:
        env.close()


# ------------------------------------------------ history_output="when_encoding"
def _rollouts(make_env, steps, **kw):
    """The same seeded rollout with the default and the lean history output."""
    out = []
    for mode in ("every_step", "when_encoding"):
        torch.manual_seed(0)
        env = TransformedEnv(make_env(), prism_transforms(small_encoder(), every=2, history_output=mode, **kw))
        check_env_specs(env, seed=0)
        env.set_seed(0)
        out.append(env.rollout(steps, break_when_any_done=False))
        env.close()
    return out


@pytest.mark.parametrize("make_env", [
    functools.partial(LineCrowdEnv, (4,), 5, num_valid=4, episode_len=torch.tensor([7, 9, 11, 13]), respawn_every=5),
    foreign_env,
], ids=["crowd", "foreign_2d_batch"])
def test_when_encoding_gives_the_same_style_outputs_without_the_history(make_env):
    kw = {} if make_env is not foreign_env else dict(
        gate_radius=10.0, position_key=("crowd", "xy"), valid_key=("crowd", "alive"), velocity_key=None,
        id_key=None, robot_index=2)
    full, lean = _rollouts(make_env, 30, **kw)
    for key in (keys.PRISM_HISTORY_MASK, keys.PRISM_Z_RAW, keys.PRISM_FRESH, keys.PRISM_Z, keys.PRISM_ALPHA):
        assert torch.equal(full["next", key], lean["next", key]), key
    assert full["next", keys.PRISM_FRESH].any(), "the rollout must take estimates"
    for key in (keys.PRISM_HISTORY, keys.PRISM_HISTORY_WRITTEN):
        assert key not in lean["next"].keys(True), key
        assert ("next",) + key not in lean.keys(True)


def test_crowd_nav_env_when_encoding_matches_every_step():
    from prism_rl.envs import CrowdNavEnv

    full, lean = _rollouts(lambda: CrowdNavEnv(num_envs=3, seed=1, time_limit=4.0), 60)
    assert full["next", "done"].any(), "the rollout must cross resets"
    for key in (keys.PRISM_Z_RAW, keys.PRISM_FRESH, keys.PRISM_Z, keys.PRISM_ALPHA):
        assert torch.equal(full["next", key], lean["next", key]), key


def test_history_with_encode_every_writes_only_the_due_rows():
    """``TrajectoryHistory(encode_every=k)``: on steps where an env is due under StyleEncoder's
    schedule, its rows equal the every-step history and the others are zero; no history otherwise."""
    T, every = 6, 3
    make = functools.partial(LineCrowdEnv, (4,), 5, num_valid=4, episode_len=torch.tensor([7, 9, 11, 13]),
                             respawn_every=5)
    full = TransformedEnv(make(), TrajectoryHistory(T)).rollout(25, break_when_any_done=False)
    env = TransformedEnv(make(), TrajectoryHistory(T, encode_every=every))
    td = env.reset()
    written = 0
    for t in range(25):
        out, td = env.step_and_maybe_reset(td.set("action", env.action_spec.rand()))
        nxt, ref = out["next"], full["next", keys.PRISM_HISTORY][:, t]
        assert torch.equal(nxt[keys.PRISM_HISTORY_MASK], full["next", keys.PRISM_HISTORY_MASK][:, t])
        if keys.PRISM_HISTORY in nxt.keys(True):
            rows = nxt[keys.PRISM_HISTORY_WRITTEN]
            assert rows.any()
            assert torch.equal(nxt[keys.PRISM_HISTORY][rows], ref[rows])
            assert (nxt[keys.PRISM_HISTORY][~rows] == 0).all()
            written += int(rows.sum())
    # each env is due at T frames, then every 3 steps: 25 steps of episodes of 7-13 steps
    assert written > 8


@pytest.mark.parametrize("history_every, style_every", [(3, 2), (2, 3)])
def test_mismatched_schedules_are_refused(history_every, style_every):
    env = TransformedEnv(LineCrowdEnv((2,), 4, episode_len=50),
                         Compose(TrajectoryHistory(6, encode_every=history_every),
                                 StyleEncoder(small_encoder(), every=style_every), StyleConfidence()))
    with pytest.raises((ValueError, KeyError), match=r"encode_every must equal StyleEncoder\(every=...\)"):
        env.rollout(20)


def test_bad_history_output_and_encode_every_are_refused():
    with pytest.raises(ValueError, match=r"history_output='sometimes' unknown; allowed: every_step, when_encoding"):
        prism_transforms(small_encoder(), history_output="sometimes")
    with pytest.raises(ValueError, match=r"encode_every must be an int >= 1, got 0"):
        TrajectoryHistory(6, encode_every=0)
