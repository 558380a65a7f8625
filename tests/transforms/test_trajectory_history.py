"""TrajectoryHistory: local frame, finite differences, partial resets, slot re-use, specs, errors."""

from __future__ import annotations

import math

import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs
from transforms_helpers import partial_reset, rotation, run, walk
from transforms_toy_envs import LineCrowdEnv, ScriptedEnv

from prism_rl.keys import PRISM_HISTORY, PRISM_HISTORY_MASK
from prism_rl.transforms import TrajectoryHistory

H, M = PRISM_HISTORY, PRISM_HISTORY_MASK


def scripted(positions, T, valid=None, ids=None, extras=None, **kw):
    env = ScriptedEnv(positions, valid, ids, extras=extras)
    kw.setdefault("velocity_key", None)
    kw.setdefault("id_key", None if ids is None else kw.get("id_key", ("agents", "id")))
    return TransformedEnv(env, TrajectoryHistory(T, **kw))


def test_local_frame_hand_computed():
    # robot walks along world +y from (1, 2) at 1 m/s; agent 1 stands at (2, 2)
    robot = torch.tensor([[1.0, 2.0 + 0.1 * k] for k in range(4)])
    other = torch.tensor([[2.0, 2.0]] * 4)
    positions = torch.stack((robot, other), 1)[:, None]  # [S=4, B=1, A=2, 2]
    frames = run(scripted(positions, T=3), 3)

    # after 1 step: window [empty, reset frame, frame 1]; the robot had zero velocity on the reset
    # frame, so the axis is its first later motion (+y); origin = robot at the reset frame (1, 2)
    h1, m1 = frames[1][H][0], frames[1][M][0]
    assert m1.tolist() == [[False, True, True], [False, True, True]]
    torch.testing.assert_close(h1[0, 1:], torch.tensor([[0.0, 0.0, 0.0, 0.0], [0.1, 0.0, 1.0, 0.0]]))
    # agent 1: world offset (1, 0) from the origin is local (0, -1) (x = +y world, y = -x world)
    torch.testing.assert_close(h1[1, 1:], torch.tensor([[0.0, -1.0, 0.0, 0.0]] * 2))
    assert (h1[:, 0] == 0).all()  # invalid frames are zero

    # after 3 steps: window = frames 1..3, origin = robot at frame 1 = (1, 2.1), axis = +y
    h3 = frames[3][H][0]
    assert frames[3][M].all()
    expected_robot = torch.tensor([[0.0, 0.0, 1.0, 0.0], [0.1, 0.0, 1.0, 0.0], [0.2, 0.0, 1.0, 0.0]])
    torch.testing.assert_close(h3[0], expected_robot)
    torch.testing.assert_close(h3[1], torch.tensor([[-0.1, -1.0, 0.0, 0.0]] * 3))


def test_standing_robot_keeps_its_last_heading():
    # the robot moves along +y for 2 steps, then stands still; T=3 windows start after it stopped
    robot = [[0.0, 0.0], [0.0, 0.1], [0.0, 0.2]] + [[0.0, 0.2]] * 5
    other = [[1.0, 0.2]] * 8
    positions = torch.tensor([robot, other]).transpose(0, 1)[:, None]  # [8, 1, 2, 2]
    frames = run(scripted(positions, T=3), 7)
    h = frames[7][H][0]  # window = frames 5..7, robot still since frame 2
    # x-axis is still +y: the other agent, 1 m along world +x of the robot, is at local (0, -1)
    torch.testing.assert_close(h[1, :, :2], torch.tensor([[0.0, -1.0]] * 3))
    torch.testing.assert_close(h[0], torch.zeros(3, 4))


def test_heading_key_defines_the_axis_of_a_standing_robot():
    positions = torch.tensor([[[0.0, 0.0], [1.0, 0.0]]] * 4)[:, None]  # nobody moves
    theta = torch.full((4, 1, 1), math.pi / 2)  # robot faces world +y
    env = scripted(positions, T=3, extras={"theta": theta}, heading_key="theta")
    h = run(env, 3)[3][H][0]
    torch.testing.assert_close(h[1, :, :2], torch.tensor([[0.0, -1.0]] * 3))
    # without heading and without motion: the world frame (documented fallback)
    h_world = run(scripted(positions, T=3), 3)[3][H][0]
    torch.testing.assert_close(h_world[1, :, :2], torch.tensor([[1.0, 0.0]] * 3))


def test_heading_index_picks_a_component():
    positions = torch.tensor([[[0.0, 0.0], [1.0, 0.0]]] * 3)[:, None]
    robot_node = torch.zeros(3, 1, 5)
    robot_node[..., 4] = math.pi  # HEIGHT's robot node [px, py, gx, gy, theta]: facing -x
    env = scripted(positions, T=2, extras={"robot": robot_node}, heading_key="robot", heading_index=4)
    h = run(env, 2)[2][H][0]
    torch.testing.assert_close(h[1, :, :2], torch.tensor([[-1.0, 0.0]] * 2), atol=1e-6, rtol=0)


@pytest.mark.parametrize("robot_still", [0, 4])
def test_history_is_invariant_to_translating_and_rotating_the_world(robot_still):
    steps, batch, agents, T = 24, (3,), 4, 8
    world = walk(steps, batch, agents, seed=1, robot_still=robot_still)
    moved = world @ rotation(2.1).T + torch.tensor([5.0, -3.0])
    shifted = world + torch.tensor([5.0, -3.0])
    a = run(scripted(world, T), steps)
    b = run(scripted(moved, T), steps)
    c = run(scripted(shifted, T), steps)
    for k, (fa, fb, fc) in enumerate(zip(a, b, c)):
        assert torch.equal(fa[M], fb[M])
        torch.testing.assert_close(fa[H], fc[H], atol=2e-5, rtol=1e-4)  # translation: always
        if k > robot_still:  # rotation: once the robot has moved (before: world-axis fallback)
            torch.testing.assert_close(fa[H], fb[H], atol=2e-5, rtol=1e-4)
    # the local frame is not the world frame
    assert not torch.allclose(a[-1][H][..., :2], world[-1][:, :, None].expand(-1, -1, T, -1))


def test_encoder_input_invariance_with_heading_and_velocity_keys():
    # same invariance when velocities come from the env and the heading from a key
    steps, T = 12, 5
    world = walk(steps, (2,), 3, seed=2)
    vel = torch.cat((torch.zeros_like(world[:1]), (world[1:] - world[:-1]) / 0.1), 0)
    theta = torch.rand(steps + 1, 2, 1)
    angle = 0.7
    moved = world @ rotation(angle).T + 1.5
    outs = []
    for pos, v, th in ((world, vel, theta), (moved, vel @ rotation(angle).T, theta + angle)):
        env = ScriptedEnv(pos, extras={"vel": v, "theta": th})
        env = TransformedEnv(env, TrajectoryHistory(T, velocity_key="vel", id_key=None, heading_key="theta"))
        outs.append(run(env, steps))
    for fa, fb in zip(*outs):
        torch.testing.assert_close(fa[H], fb[H], atol=2e-5, rtol=1e-4)


def test_finite_differences_match_the_velocity_key():
    kw = dict(batch_size=(2,), num_agents=4, num_valid=3, episode_len=100, seed=3)
    with_vel = TransformedEnv(LineCrowdEnv(**kw), TrajectoryHistory(6))
    fd = TransformedEnv(LineCrowdEnv(**kw), TrajectoryHistory(6, velocity_key=None))
    a, b = run(with_vel, 8)[-1], run(fd, 8)[-1]
    torch.testing.assert_close(a[H], b[H], atol=1e-4, rtol=1e-4)
    # finite differences are zero on an agent's first frame
    first = run(fd, 0)[0][H]
    assert (first[..., -1, 2:] == 0).all()


def test_partial_reset_clears_only_the_reset_envs():
    env = TransformedEnv(LineCrowdEnv((3,), 4, episode_len=100), TrajectoryHistory(5))
    frames = run(env, 6)
    before = frames[-1]
    assert before[M][:, 0].sum(-1).tolist() == [5, 5, 5]
    after = partial_reset(env, before, [False, True, False])
    counts = after[M].sum(-1)  # [3, A]
    assert counts[1].tolist() == [1, 1, 1, 1]  # restarted with the reset frame only
    assert counts[0].tolist() == [5] * 4 and counts[2].tolist() == [5] * 4
    torch.testing.assert_close(after[H][[0, 2]], before[H][[0, 2]])
    # the next step continues every env from its own state
    nxt = env.rand_step(after)["next"]
    assert nxt[M].sum(-1)[:, 0].tolist() == [5, 2, 5]
    # (the window moved on, so the origin moved; the robot's heading did not: velocities shift)
    torch.testing.assert_close(nxt[H][0, :, :-1, 2:], before[H][0, :, 1:, 2:], atol=1e-5, rtol=0)


def test_rollout_auto_resets_done_envs_only():
    env = TransformedEnv(LineCrowdEnv((2,), 3, episode_len=torch.tensor([4, 100])), TrajectoryHistory(6))
    td = env.rollout(7, break_when_any_done=False)
    counts = td[M][:, :, 0].sum(-1)  # frames of the robot seen by the policy at each step
    assert counts[0].tolist() == [1, 2, 3, 4, 1, 2, 3]  # env 0 reset after its 4th step
    assert counts[1].tolist() == [1, 2, 3, 4, 5, 6, 6]


def test_slot_reuse_starts_an_empty_history():
    env = TransformedEnv(LineCrowdEnv((2,), 4, num_valid=3, respawn_every=4), TrajectoryHistory(6))
    frames = run(env, 5)
    counts = frames[4][M].sum(-1)  # slot 2 got a new agent (new id) at step 4
    assert counts[:, 2].tolist() == [1, 1]
    assert counts[:, :2].tolist() == [[5, 5], [5, 5]]
    assert counts[:, 3].tolist() == [0, 0]  # padding
    assert frames[5][M].sum(-1)[:, 2].tolist() == [2, 2]
    assert (frames[4][H][:, 2, :-1] == 0).all() and (frames[4][H][:, 3] == 0).all()
    # finite differences do not bridge two agents: zero velocity on the new agent's first frame
    fd = TransformedEnv(LineCrowdEnv((2,), 4, num_valid=3, respawn_every=4),
                        TrajectoryHistory(6, velocity_key=None))
    assert (run(fd, 4)[4][H][:, 2, -1, 2:] == 0).all()
    # without ids a slot is one agent: its history continues
    no_ids = TransformedEnv(LineCrowdEnv((2,), 4, num_valid=3, respawn_every=4),
                            TrajectoryHistory(6, id_key=None))
    assert run(no_ids, 4)[4][M].sum(-1)[:, 2].tolist() == [5, 5]


def test_invalid_frames_are_masked_and_zero():
    positions = walk(4, (1,), 3)
    valid = torch.ones(5, 1, 3, dtype=torch.bool)
    valid[2, 0, 1] = False  # agent 1 missing on frame 2
    frames = run(scripted(positions, T=5, valid=valid), 4)
    m, h = frames[4][M][0], frames[4][H][0]
    assert m[1].tolist() == [True, True, False, True, True]
    assert (h[1, 2] == 0).all()
    assert (h[1, 3, 2:] == 0).all()  # no finite difference across the gap


def test_robot_index_selects_the_frame_owner():
    positions = walk(6, (2,), 3, seed=4)
    swapped = positions[..., [2, 1, 0], :]
    a = run(scripted(positions, T=4), 6)[-1][H]
    b = run(scripted(swapped, T=4, robot_index=2), 6)[-1][H]
    torch.testing.assert_close(a, b[:, [2, 1, 0]])
    c = run(scripted(swapped, T=4, robot_index=-1), 6)[-1][H]
    torch.testing.assert_close(b, c)


@pytest.mark.parametrize("batch", [(), (2, 3)])
def test_any_batch_shape_and_specs(batch):
    env = TransformedEnv(LineCrowdEnv(batch, 3, num_valid=2, episode_len=5), TrajectoryHistory(4))
    check_env_specs(env, seed=0)
    td = env.rollout(6, break_when_any_done=False)
    assert td[H].shape == (*batch, 6, 3, 4, 4)
    assert td[M].shape == (*batch, 6, 3, 4)
    spec = env.observation_spec
    assert spec[H].shape == (*batch, 3, 4, 4) and spec[M].dtype == torch.bool


def test_state_buffers_are_registered_and_lazy():
    t = TrajectoryHistory(4)
    assert t._frames is None and "_frames" in t._buffers  # registered, sized on first use
    env = TransformedEnv(LineCrowdEnv((2,), 3), t)
    env.reset()
    buffers = dict(t.named_buffers())
    assert buffers["_frames"].shape == (2, 3, 4, 4) and buffers["_valid"].dtype == torch.bool
    assert t.state_dict() == {}  # per-episode state is not checkpointed


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize("T", [0, -3, 2.5, True])
def test_bad_T(T):
    with pytest.raises(ValueError, match=r"TrajectoryHistory: T must be an int >= 1"):
        TrajectoryHistory(T)


@pytest.mark.parametrize("dt", [0, -0.1, float("inf"), "x"])
def test_bad_dt(dt):
    with pytest.raises(ValueError, match=r"TrajectoryHistory: dt must be a finite number > 0"):
        TrajectoryHistory(5, dt=dt)


def test_heading_index_without_key():
    with pytest.raises(ValueError, match="heading_index=4 needs a heading_key"):
        TrajectoryHistory(5, heading_index=4)


def test_missing_in_key_names_the_role_and_key():
    env = TransformedEnv(LineCrowdEnv((2,), 3, position_key="xy"), TrajectoryHistory(5))
    with pytest.raises(KeyError, match=r'position_key=\("agents", "position"\) is not in the env'):
        env.observation_spec
    env = TransformedEnv(LineCrowdEnv((2,), 3, velocity_key=None), TrajectoryHistory(5))
    with pytest.raises(KeyError, match=r'velocity_key=\("agents", "velocity"\).*velocity_key=\.\.\.'):
        env.observation_spec


def test_missing_key_at_runtime():
    t = TrajectoryHistory(5, id_key="ids")
    env = TransformedEnv(LineCrowdEnv((2,), 3), t)
    with pytest.raises(KeyError, match=r'TrajectoryHistory: id_key="ids" not found'):
        env.reset()


def test_wrong_shapes_are_reported():
    positions = torch.zeros(3, 1, 2, 2)
    env = ScriptedEnv(positions, extras={"v": torch.zeros(3, 1, 2, 3)})
    with pytest.raises(ValueError, match=r'velocity_key="v" must have shape \[1, 2, 2\]'):
        TransformedEnv(env, TrajectoryHistory(3, velocity_key="v", id_key=None)).observation_spec
    env = ScriptedEnv(torch.zeros(3, 1, 2, 2), extras={"p3": torch.zeros(3, 1, 2, 3)})
    with pytest.raises(ValueError, match=r'position_key="p3" must have shape \[\*, A, 2\]'):
        TransformedEnv(env, TrajectoryHistory(3, position_key="p3", velocity_key=None, id_key=None)).observation_spec


def test_robot_index_out_of_range():
    env = TransformedEnv(ScriptedEnv(torch.zeros(3, 1, 2, 2)),
                         TrajectoryHistory(3, velocity_key=None, id_key=None, robot_index=2))
    with pytest.raises(ValueError, match=r"robot_index=2 is out of range for 2 agent slots"):
        env.observation_spec


def test_standalone_forward_is_refused():
    with pytest.raises(NotImplementedError, match="stateful"):
        TrajectoryHistory(3)(run(ScriptedEnv(torch.zeros(2, 1, 2, 2)), 0)[0])
