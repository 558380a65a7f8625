"""StyleEncoder: schedule, per-env counters under partial resets, gate radius, z = 0 rule, errors."""

from __future__ import annotations

import pytest
import torch
from torch import nn
from torchrl.envs import Compose, TransformedEnv
from transforms_helpers import partial_reset, run, walk
from transforms_toy_envs import LineCrowdEnv, ScriptedEncoder, ScriptedEnv

from prism_rl.keys import PRISM_FRESH, PRISM_Z_RAW
from prism_rl.models import PrismEncoder
from prism_rl.transforms import StyleEncoder, TrajectoryHistory

Z, FRESH = PRISM_Z_RAW, PRISM_FRESH


def make_env(positions, T, encoder, valid=None, **style_kw):
    history = TrajectoryHistory(T, velocity_key=None, id_key=None)
    return TransformedEnv(ScriptedEnv(positions, valid), Compose(history, StyleEncoder(encoder, **style_kw)))


def huddle(frames: int, batch=(1,)) -> torch.Tensor:
    """Three agents standing within 1 m of each other: ``[frames, *batch, 3, 2]``."""
    pos = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    return pos.expand(frames, *batch, 3, 2).clone()


def test_first_estimate_once_T_frames_exist_then_every_k_steps():
    enc = ScriptedEncoder(out_dim=2)
    frames = run(make_env(huddle(20), T=5, encoder=enc, every=3), 15)
    fresh_steps = [k for k, f in enumerate(frames) if f[FRESH].any()]
    assert fresh_steps == [4, 7, 10, 13]  # k = 4 is the 5th frame (reset frame + 4 steps)
    # every target takes an estimate; the robot (slot 0) is context only and keeps z = 0
    assert all(f[FRESH][0, 1:].all() and not f[FRESH][0, 0] for k, f in enumerate(frames) if k in fresh_steps)
    assert all((f[Z][0, 0] == 0).all() for f in frames)
    held = [frames[k][Z][0, 1, 0].item() for k in range(16)]
    assert held == [0.0] * 4 + [1.0] * 3 + [2.0] * 3 + [3.0] * 3 + [4.0] * 3
    assert len(enc.calls) == 4
    assert enc.calls[0][0].shape == (1, 3, 5, 4) and enc.calls[0][1].shape == (1, 3, 5)


def test_counters_are_per_env_and_reset_aware():
    enc = ScriptedEncoder(out_dim=2)
    env = make_env(huddle(30, batch=(2,)), T=5, encoder=enc, every=3)
    frames = run(env, 6)
    td = partial_reset(env, frames[-1], [True, False])
    assert not td[FRESH].any()
    assert td[Z][0].abs().sum() == 0 and td[Z][1].abs().sum() > 0  # env 0 cleared, env 1 held
    seen = {}
    for k in range(7, 14):
        td = env.rand_step(td)["next"]
        seen[k] = td[FRESH].any(-1).tolist()
    # env 1 keeps its schedule (4, 7, 10, 13); env 0 restarted at step 6 -> due at 6+4, 6+7
    assert seen[7] == [False, True]
    assert seen[10] == [True, True] and seen[13] == [True, True]
    assert [k for k in seen if any(seen[k])] == [7, 10, 13]
    # one batched call per step over the due envs only
    assert [c[0].shape[0] for c in enc.calls] == [2, 1, 2, 2]


def test_target_with_fewer_than_T_valid_frames_gets_zero():
    valid = torch.ones(12, 1, 3, dtype=torch.bool)
    valid[:3, 0, 1] = False  # agent 1 appears at frame 3
    enc = ScriptedEncoder(out_dim=2)
    frames = run(make_env(huddle(12), T=3, encoder=enc, every=1, valid=valid), 8)
    z1 = [frames[k][Z][0, 1, 0].item() for k in range(9)]
    fresh1 = [bool(frames[k][FRESH][0, 1]) for k in range(9)]
    assert fresh1 == [False] * 5 + [True] * 4  # frames 3, 4, 5 -> first full window at k = 5
    assert z1[:5] == [0.0] * 5
    assert z1[5:] == [4.0, 5.0, 6.0, 7.0]  # calls start at k = 2 (robot and agent 2 are full)
    assert [bool(frames[k][FRESH][0, 2]) for k in range(9)] == [False, False] + [True] * 7


def test_gate_radius_holds_the_estimate_of_isolated_targets():
    # robot at the origin, agent 1 1 m away; agent 2 far away, then 2.4 m from agent 1, then
    # 2.6 m from everyone, then far again
    x2 = [10.0] * 5 + [3.4] * 3 + [3.6] * 2 + [10.0] * 3
    positions = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [x, 0.0]] for x in x2])[:, None]
    enc = ScriptedEncoder(out_dim=2)
    frames = run(make_env(positions, T=2, encoder=enc, every=1, gate_radius=2.5), 12)
    fresh2 = [bool(f[FRESH][0, 2]) for f in frames]
    assert fresh2 == [False] * 5 + [True] * 3 + [False] * 5
    z2 = [f[Z][0, 2, 0].item() for f in frames]
    assert z2[:5] == [0.0] * 5  # never near anyone yet
    assert z2[5:8] == [5.0, 6.0, 7.0]  # calls 1..4 ran at k = 1..4 (for agent 1)
    assert z2[8:] == [7.0] * 5  # held while isolated
    # the robot counts as a neighbour: agent 1, near the robot only, is always gated in
    assert all(bool(f[FRESH][0, 1]) and not bool(f[FRESH][0, 0]) for f in frames[1:])


def test_inf_gate_radius_disables_the_gate():
    positions = torch.tensor([[[0.0, 0.0], [100.0, 0.0]]] * 4)[:, None]
    frames = run(make_env(positions, T=2, encoder=ScriptedEncoder(2), every=1,
                          gate_radius=float("inf")), 3)
    assert frames[3][FRESH][0, 1]


def test_an_encoder_taking_targets_gets_the_fresh_mask():
    class WithTargets(ScriptedEncoder):
        def forward(self, history, mask, targets=None):
            self.targets = targets.clone()
            return super().forward(history, mask)

    enc = WithTargets(out_dim=2)
    x2 = [10.0] * 4  # agent 2 isolated: gated out
    positions = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [x, 0.0]] for x in x2])[:, None]
    frames = run(make_env(positions, T=2, encoder=enc, every=1), 2)
    assert enc.targets.tolist() == [[False, True, False]]
    assert frames[2][FRESH].tolist() == enc.targets.tolist()


def test_robot_index_none_makes_every_slot_a_target():
    frames = run(make_env(huddle(4), T=2, encoder=ScriptedEncoder(2), every=1, robot_index=None), 2)
    assert frames[2][FRESH].all()
    env = make_env(huddle(4), T=2, encoder=ScriptedEncoder(2), every=1, robot_index=3)
    with pytest.raises(ValueError, match=r"StyleEncoder: robot_index=3 is out of range for 3 agent slots"):
        env.observation_spec


def test_encoder_runs_frozen_in_eval_mode_without_grad():
    enc = ScriptedEncoder(out_dim=2)
    enc.train()
    env = make_env(huddle(8), T=2, encoder=enc, every=1)
    env.train()
    run(env, 3)
    assert enc.modes == [False] * 3 and enc.grad_enabled == [False] * 3


def test_prism_encoder_output_is_held_unchanged():
    enc = PrismEncoder(d_model=16, heads=2, T=4)
    weights = {k: v.clone() for k, v in enc.state_dict().items()}
    env = make_env(huddle(12, batch=(2,)), T=4, encoder=enc, every=2)
    frames = run(env, 6)
    assert frames[6][Z].shape == (2, 3, 128)
    with torch.no_grad():
        expected = enc(frames[5]["prism", "history"], frames[5]["prism", "history_mask"])
    torch.testing.assert_close(frames[5][Z][:, 1:], expected[:, 1:], atol=1e-5, rtol=1e-5)
    assert (frames[5][Z][:, 0] == 0).all()  # the robot is not a target
    torch.testing.assert_close(frames[6][Z], frames[5][Z])  # held between runs
    assert all(torch.equal(weights[k], v) for k, v in enc.state_dict().items())
    assert not enc.training


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize("every", [0, -1, 1.5])
def test_bad_every(every):
    with pytest.raises(ValueError, match=r"StyleEncoder: every must be an int >= 1"):
        StyleEncoder(ScriptedEncoder(), every=every)


@pytest.mark.parametrize("radius", [0.0, -2.5, "near"])
def test_bad_gate_radius(radius):
    with pytest.raises(ValueError, match=r"StyleEncoder: gate_radius must be a number > 0"):
        StyleEncoder(ScriptedEncoder(), gate_radius=radius)


def test_encoder_without_out_dim():
    with pytest.raises(ValueError, match=r"encoder must have an int attribute out_dim"):
        StyleEncoder(nn.Linear(4, 4))
    with pytest.raises(TypeError, match=r"encoder must be an nn.Module"):
        StyleEncoder(lambda h, m: h)


def test_missing_history_names_the_key():
    env = TransformedEnv(LineCrowdEnv((2,), 3), StyleEncoder(ScriptedEncoder()))
    with pytest.raises(KeyError, match=r'history_key=\("prism", "history"\) is not in the env'):
        env.observation_spec


def test_encoder_with_wrong_output_shape():
    class Bad(ScriptedEncoder):
        def forward(self, history, mask):
            return torch.zeros(history.shape[0], 7)

    env = make_env(huddle(4), T=2, encoder=Bad(out_dim=3), every=1)
    with pytest.raises(ValueError, match=r"encoder returned shape \[1, 7\], expected \[M, A, out_dim=3\]"):
        run(env, 2)


def test_encoder_dtype_runs_a_private_cast_copy():
    enc = PrismEncoder(d_model=16, heads=2, T=3).eval()
    style = StyleEncoder(enc, every=1, encoder_dtype=torch.bfloat16)
    assert enc.embed.weight.dtype == torch.float32  # the caller's module is untouched
    assert style.encoder.embed.weight.dtype == torch.bfloat16
    env = TransformedEnv(ScriptedEnv(walk(6, (2,), 3, seed=3)),
                         Compose(TrajectoryHistory(3, velocity_key=None, id_key=None), style))
    frames = run(env, 3)
    assert frames[3][Z].dtype == torch.float32
    with torch.no_grad():
        exact = enc(frames[3]["prism", "history"], frames[3]["prism", "history_mask"])
    err = (frames[3][Z] - exact).norm(dim=-1) / exact.norm(dim=-1).clamp_min(1e-6)
    assert err[:, 1:].max() < 0.05 and (frames[3][Z][:, 0] == 0).all()
    with pytest.raises(ValueError, match=r"encoder_dtype must be a floating torch.dtype"):
        StyleEncoder(enc, encoder_dtype=torch.int8)
