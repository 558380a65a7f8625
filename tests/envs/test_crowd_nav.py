"""CrowdNavEnv: specs, determinism, partial resets, collision causes, replay, rewards, bad input."""

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from prism_rl import keys
from prism_rl.envs import CrowdNavEnv, make_env
from prism_rl.sim import SETTINGS, Scenario


def scenario(robot=(0.0, 0.0), heading=0.0, goal=(-3.0, -3.0), humans=(), goals=None, mu=None, boxes=(),
             sees=None):
    humans = np.asarray(humans, float).reshape(-1, 2)
    return Scenario(robot_position=robot, robot_heading=heading, robot_goal=goal, human_positions=humans,
                    human_goals=humans if goals is None else goals,
                    human_stiffness=np.full(len(humans), 0.5) if mu is None else mu,
                    boxes=np.asarray(boxes, float).reshape(-1, 4), human_sees_robot=sees)


def drive(env, action, steps):
    """Step with a constant action until done; return the final step's ``next`` tensordict."""
    td = env.reset()
    for _ in range(steps):
        td["action"] = action.clone()
        td = env.step(td)
        if td["next", "done"].any():
            return td["next"]
        td = td["next"]
    raise AssertionError(f"episode did not end within {steps} steps")


@pytest.mark.parametrize("setting", list(SETTINGS))
def test_check_env_specs(setting):
    env = CrowdNavEnv(num_envs=3, setting=setting, seed=0)
    check_env_specs(env)
    td = env.reset()
    assert td[keys.OBS_HUMANS].shape == (3, 14, 4)
    assert td[keys.AGENTS_POSITION].shape == (3, 15, 2)
    lo, hi = SETTINGS[setting]["num_humans"]
    counts = td[keys.AGENTS_VALID][:, 1:].sum(-1)
    assert ((counts >= lo) & (counts <= hi)).all()
    env.close()


def test_continuous_action_space_specs():
    env = CrowdNavEnv(num_envs=2, seed=0, action_space="continuous")
    check_env_specs(env)
    assert env.action_spec.shape == (2, 2)
    env.close()


def _rollout(seed, steps=60, num_envs=3, **overrides):
    env = CrowdNavEnv(num_envs=num_envs, seed=seed, **overrides)
    gen = torch.Generator().manual_seed(0)
    td = env.reset()
    frames = []
    for _ in range(steps):
        td["action"] = torch.randint(0, 9, (num_envs,), generator=gen)
        out, td = env.step_and_maybe_reset(td)
        frames.append(out.clone())
    env.close()
    return torch.stack(frames)


def test_same_seed_same_actions_bit_identical():
    a, b = _rollout(11), _rollout(11)
    for key in a.keys(True, True):
        x, y = a.get(key), b.get(key)
        if x.is_floating_point():  # NaN (stiffness of the robot and padding) compares equal to NaN
            x, y = torch.nan_to_num(x, nan=-123.0), torch.nan_to_num(y, nan=-123.0)
        assert torch.equal(x, y), key
    c = _rollout(12)
    assert not torch.equal(a[keys.AGENTS_POSITION], c[keys.AGENTS_POSITION])


def test_reseeding_replays_scenarios_and_agent_ids():
    env = CrowdNavEnv(num_envs=2, seed=3)
    first = [env.reset() for _ in range(3)]
    env.set_seed(3)
    again = [env.reset() for _ in range(3)]
    for a, b in zip(first, again):
        assert torch.equal(a[keys.AGENTS_ID], b[keys.AGENTS_ID])
        assert torch.equal(a[keys.AGENTS_POSITION], b[keys.AGENTS_POSITION])
    ids = [td[keys.AGENTS_ID][:, 0].tolist() for td in first]  # the robot's id: one per (env, episode)
    assert len({i for row in ids for i in row}) == 6, ids
    env.close()


def test_pybullet_rebuild_keeps_the_episode():
    """Rebuilding the PyBullet client at every reset (to free shapes) changes nothing."""
    a, b = _rollout(3, steps=80, time_limit=3.0), _rollout(3, steps=80, time_limit=3.0, max_cached_shapes=0)
    assert a["next", "done"].any(), "the rollout must cross a reset"
    for key in (keys.OBS_LIDAR, keys.AGENTS_POSITION, keys.OBS_HUMANS, "reward"):
        assert torch.equal(a["next"].get(key), b["next"].get(key)), key


def test_env_i_has_its_own_scenario_stream():
    small, big = CrowdNavEnv(num_envs=2, seed=5), CrowdNavEnv(num_envs=4, seed=5)
    a, b = small.reset(), big.reset()
    assert torch.equal(a[keys.OBS_ROBOT], b[keys.OBS_ROBOT][:2]), "env i's scenarios do not depend on N"
    assert not torch.equal(a[keys.OBS_ROBOT][0], a[keys.OBS_ROBOT][1])
    small.close(), big.close()


def test_partial_reset_leaves_other_envs_untouched():
    env = CrowdNavEnv(num_envs=3, seed=2)
    td = env.reset()
    for _ in range(5):
        td["action"] = torch.full((3,), 7)
        td = env.step(td)["next"]
    before = td.clone()
    request = before.clone()
    request["_reset"] = torch.tensor([[False], [True], [False]])
    after = env.reset(request)
    for key in (keys.OBS_ROBOT, keys.OBS_LIDAR, keys.AGENTS_POSITION, keys.OBS_HUMANS):
        assert torch.equal(after[key][[0, 2]], before[key][[0, 2]]), key
        assert not torch.equal(after[key][1], before[key][1]), key
    assert after[keys.episode_key("nav_time")][1].item() == 0.0
    assert after[keys.episode_key("nav_time")][0].item() == pytest.approx(0.5)
    ids_before, ids_after = before[keys.AGENTS_ID], after[keys.AGENTS_ID]
    assert torch.equal(ids_after[[0, 2]], ids_before[[0, 2]])
    assert not set(ids_after[1].tolist()) - {-1} & set(ids_before[1].tolist()), "new episode, new ids"
    env.close()


def test_collision_with_wall():
    env = CrowdNavEnv(num_envs=1, scenarios=[scenario(robot=(3.5, 0.0), heading=0.0)], action_space="continuous")
    final = drive(env, torch.tensor([[0.5, 0.0]]), 30)
    assert final[keys.episode_key("collision_obstacle")].item()
    assert not final[keys.episode_key("collision_human")].item()
    assert final["terminated"].item() and not final["truncated"].item()
    assert final["reward"].item() == pytest.approx(-20.0 - 0.025, abs=1e-5)
    # the wall's inner face is at 4.5: contact when x > 4.5 - 0.18
    x = final[keys.OBS_ROBOT][0, 0].item()
    assert 4.32 < x <= 4.32 + 0.05 + 1e-6
    env.close()


def test_collision_with_box():
    sc = scenario(robot=(0.0, 0.0), heading=np.pi / 2, boxes=[(0.0, 2.0, 0.5, 0.5)])
    env = CrowdNavEnv(num_envs=1, scenarios=[sc], action_space="continuous")
    final = drive(env, torch.tensor([[0.5, 0.0]]), 40)
    assert final[keys.episode_key("collision_obstacle")].item()
    y = final[keys.OBS_ROBOT][0, 1].item()
    assert 1.5 - 0.18 < y <= 1.5 - 0.18 + 0.05 + 1e-6
    env.close()


def test_collision_with_human():
    # a human that ignores the robot walks head-on into it
    sc = scenario(robot=(0.0, 0.0), humans=[(3.0, 0.0)], goals=[(-4.0, 0.0)], sees=[False])
    env = CrowdNavEnv(num_envs=1, scenarios=[sc], action_space="continuous")
    final = drive(env, torch.tensor([[0.5, 0.0]]), 60)
    assert final[keys.episode_key("collision_human")].item()
    assert not final[keys.episode_key("collision_obstacle")].item()
    assert final[keys.episode_key("min_human_distance")].item() < 0
    env.close()


def test_success_timeout_and_rewards():
    sc = scenario(robot=(0.0, 0.0), goal=(1.02, 0.0))
    env = CrowdNavEnv(num_envs=1, scenarios=[sc], action_space="continuous")
    td = env.reset()
    td["action"] = torch.tensor([[0.5, 0.0]])
    first = env.step(td)["next"]
    # potential 2 * (1.02 - 0.97) = 0.1 (at the clip), minus the time penalty
    assert first["reward"].item() == pytest.approx(0.1 - 0.025, abs=1e-5)
    final = drive(env, torch.tensor([[0.5, 0.0]]), 30)
    assert final[keys.episode_key("success")].item()
    assert final["reward"].item() == pytest.approx(20.0 - 0.025, abs=1e-5)
    assert final[keys.episode_key("nav_time")].item() == pytest.approx(1.5)
    assert final[keys.episode_key("path_length")].item() == pytest.approx(0.75)
    env.close()

    env = CrowdNavEnv(num_envs=1, scenarios=[sc], time_limit=1.0)
    final = drive(env, torch.tensor([4]), 20)  # keep still
    assert final[keys.episode_key("timeout")].item() and final["truncated"].item()
    assert not final["terminated"].item()
    assert final[keys.episode_key("nav_time")].item() == pytest.approx(1.0)
    env.close()


def test_spin_and_backward_penalties():
    env = CrowdNavEnv(num_envs=1, scenarios=[scenario(goal=(4.0, 4.0))], action_space="continuous")
    td = env.reset()
    td["action"] = torch.tensor([[-0.2, 1.0]])
    r = env.step(td)["next", "reward"].item()
    # potential: moving away, clipped at -0.1 at most; spin -min(0.05 * 1, 0.05); back -0.1 * 0.2; time
    d0 = np.hypot(4, 4)
    th = 0.1
    pos = np.array([-0.2 * np.cos(th) * 0.1, -0.2 * np.sin(th) * 0.1])
    potential = np.clip(2 * (d0 - np.linalg.norm(np.array([4.0, 4.0]) - pos)), -0.1, 0.1)
    assert r == pytest.approx(potential - 0.05 - 0.02 - 0.025, abs=1e-5)
    env.close()


def test_observation_frames_and_masks():
    sc = scenario(robot=(0.0, 0.0), heading=np.pi / 2, humans=[(0.0, 2.0), (-1.0, 0.0), (3.0, 0.0)],
                  boxes=[(2.0, 0.0, 0.3, 0.3)], sees=[False, False, False])
    env = CrowdNavEnv(num_envs=1, scenarios=[sc], privileged=True)
    td = env.reset()
    # robot faces +y: the human at (0, 2) is 2 m ahead (rel x = 2); (-1, 0) is 1 m to the right (rel y = -1)
    humans, mask, slot = td[keys.OBS_HUMANS][0], td[keys.OBS_HUMAN_MASK][0], td[keys.OBS_HUMAN_SLOT][0]
    assert mask.tolist()[:3] == [True, True, False], "the human behind the box is hidden"
    assert slot.tolist()[:3] == [2, 1, -1], "rows sorted by distance, joined to agents slots"
    torch.testing.assert_close(humans[0, :2], torch.tensor([0.0, 1.0]), atol=1e-5, rtol=0)
    torch.testing.assert_close(humans[1, :2], torch.tensor([2.0, 0.0]), atol=1e-5, rtol=0)
    assert humans[2:].abs().sum() == 0
    assert td[keys.AGENTS_VALID][0].tolist()[:5] == [True, True, True, True, False]
    # observed: the robot and the humans in its line of sight (slot 3 is behind the box)
    assert td[keys.AGENTS_OBSERVED][0].tolist()[:5] == [True, True, True, False, False]
    stiff = td[keys.AGENTS_STIFFNESS][0]
    assert torch.isnan(stiff[0]) and torch.isnan(stiff[4:]).all() and (stiff[1:4] == 0.5).all()
    np.testing.assert_allclose(td[keys.AGENTS_POSITION][0, 3].numpy(), [3.0, 0.0])
    assert td[keys.OBS_LIDAR][0, 0].item() == pytest.approx(4.5)  # straight ahead (+y) to the wall
    assert td[keys.OBS_LIDAR][0, 135].item() == pytest.approx(1.7, abs=1e-5)  # ray 135: -x... 270 deg = +x
    env.close()


def test_privileged_keys_are_opt_in():
    """Without ``privileged=True`` the ground truth is in neither the specs nor the tensordicts."""
    env = CrowdNavEnv(num_envs=2, seed=0)
    td = env.rollout(3, break_when_any_done=False)
    spec_keys = set(env.observation_spec.keys(True, True))
    for key in keys.PRIVILEGED_KEYS:
        assert key not in spec_keys and key not in td.keys(True) and ("next", *key) not in td.keys(True)
    assert keys.AGENTS_OBSERVED in spec_keys
    env.close()
    env = CrowdNavEnv(num_envs=2, seed=0, privileged=True)
    check_env_specs(env, seed=0)
    td = env.rollout(3, break_when_any_done=False)
    for key in keys.PRIVILEGED_KEYS:
        assert key in env.observation_spec.keys(True, True) and ("next", *key) in td.keys(True)
    env.close()
    with pytest.raises(ValueError, match="privileged='yes' must be true or false"):
        CrowdNavEnv(privileged="yes")


def test_observed_is_the_agent_slot_view_of_the_human_mask():
    env = CrowdNavEnv(num_envs=3, seed=2, setting="more_constrained")
    td = env.rollout(20, break_when_any_done=False)
    obs = td["next"]
    observed, slot, mask = obs[keys.AGENTS_OBSERVED], obs[keys.OBS_HUMAN_SLOT], obs[keys.OBS_HUMAN_MASK]
    from_rows = torch.zeros_like(observed)
    from_rows[..., 0] = True
    from_rows.scatter_(-1, slot.clamp(min=0), mask | from_rows.gather(-1, slot.clamp(min=0)))
    assert torch.equal(observed, from_rows)
    assert not (observed & ~obs[keys.AGENTS_VALID]).any()
    env.close()


def test_velocity_is_finite_difference():
    env = CrowdNavEnv(num_envs=2, seed=4)
    td = env.reset()
    assert td[keys.AGENTS_VELOCITY].abs().sum() == 0
    td["action"] = torch.full((2,), 7)
    nxt = env.step(td)["next"]
    fd = (nxt[keys.AGENTS_POSITION] - td[keys.AGENTS_POSITION]) / 0.1
    valid = nxt[keys.AGENTS_VALID]
    torch.testing.assert_close(nxt[keys.AGENTS_VELOCITY][valid], fd[valid], atol=1e-4, rtol=0)
    env.close()


def test_scenario_replay_is_exact_and_cycles():
    source = CrowdNavEnv(num_envs=2, seed=9)
    first = source.reset()
    # the same generators give the two scenarios source just played
    gen = CrowdNavEnv(num_envs=2, seed=9)
    scenarios = [gen._next_scenario(0), gen._next_scenario(1)]
    replay = CrowdNavEnv(num_envs=2, scenarios=scenarios)
    again = replay.reset()
    assert replay.scenario_index.tolist() == [0, 1]
    for key in (keys.OBS_ROBOT, keys.OBS_HUMANS, keys.OBS_LIDAR, keys.AGENTS_POSITION):
        assert torch.equal(first[key], again[key]), key
    # cycling: the next reset of env 0 replays scenarios[0] again
    request = again.clone()
    request["_reset"] = torch.tensor([[True], [False]])
    after = replay.reset(request)
    assert torch.equal(after[keys.OBS_ROBOT][0], first[keys.OBS_ROBOT][0])
    assert replay.scenario_index.tolist() == [2, 1] and replay.current_scenarios[0] is scenarios[0]
    for env in (source, gen, replay):
        env.close()


def test_render_shows_the_arena():
    env = CrowdNavEnv(num_envs=2, seed=0)
    env.reset()
    img = env.render(1, 64, 64)
    assert img.shape == (64, 64, 3) and img.dtype == np.uint8
    assert img.std() > 10, "not a blank image"
    with pytest.raises(IndexError):
        env.render(2)
    env.close()


def test_make_env_from_yaml(tmp_path):
    import yaml

    from pathlib import Path

    for setting, ranges in SETTINGS.items():
        cfg = yaml.safe_load((Path(__file__).parents[2] / "conf" / "env" / f"{setting}.yaml").read_text())
        assert cfg["setting"] == setting
        assert tuple(cfg["num_humans"]) == ranges["num_humans"] and tuple(cfg["num_boxes"]) == ranges["num_boxes"]
    env = make_env({"setting": "less_crowded", "lidar_rays": 90}, num_envs=2, seed=0)
    assert env.reset()[keys.OBS_LIDAR].shape == (2, 90)
    env.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"setting": "crowded"}, "valid settings: train, less_crowded, more_crowded"),
        ({"num_humans": (-1, 3)}, "num_humans.*>= 0"),
        ({"num_boxes": (5, 2)}, "num_boxes.*min <= max"),
        ({"num_humans": (5, 20)}, "max_humans"),
        ({"action_space": "joystick"}, "action_space.*discrete, continuous"),
        ({"lidar_rays": 0}, "lidar_rays"),
        ({"num_envs": 0}, "num_envs"),
    ],
)
def test_bad_config_raises_naming_the_field(kwargs, match):
    kwargs = {"num_envs": 1, **kwargs}
    with pytest.raises(ValueError, match=match):
        CrowdNavEnv(**kwargs)


def test_unknown_option_lists_valid_ones():
    with pytest.raises(TypeError, match="lidar_rays"):
        CrowdNavEnv(num_envs=1, lidar_ray=10)


def test_wrong_action_shape_raises():
    env = CrowdNavEnv(num_envs=2, seed=0)
    td = env.reset()
    with pytest.raises(ValueError, match=r"action must have shape \[2\]"):
        env.step(td.clone().set("action", torch.zeros(2, 3, dtype=torch.int64)))
    with pytest.raises(ValueError, match=r"action indices must lie in \[0, 9\)"):
        env.step(td.clone().set("action", torch.tensor([0, 9])))
    env.close()


def test_tiled_arenas_never_see_each_other():
    # env 1 has a blind human walking through the arena-frame point where env 0's robot stands still
    still = scenario(robot=(0.0, 0.0), goal=(3.0, 3.0))
    walker = scenario(robot=(-3.0, -3.0), goal=(3.0, -3.0), humans=[(2.0, 0.0)], goals=[(-4.0, 0.0)], sees=[False])
    env = CrowdNavEnv(num_envs=2, scenarios=[still, walker])
    td = env.reset()
    for _ in range(80):
        td["action"] = torch.tensor([4, 4])
        td = env.step(td)["next"]
        assert not td["done"][0].item(), "env 0 saw a body of env 1"
    assert td[keys.AGENTS_POSITION][1, 1, 0].item() < -1.0, "env 1's human walked through (0, 0)"
    env.close()


def test_inside_serial_env():
    from torchrl.envs import SerialEnv

    env = SerialEnv(2, lambda: CrowdNavEnv(num_envs=2, seed=0))
    check_env_specs(env)
    assert env.rollout(3)[keys.OBS_HUMANS].shape == (2, 2, 3, 14, 4)  # [workers, envs, time, K, 4]
    env.close()
