"""The gymnasium env: ``check_env`` conformance, seeded reproducibility (agent ids included), info
contents, and training by another RL library (Stable-Baselines3, slow)."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import prism_rl  # noqa: F401  (registers the gymnasium id)
from prism_rl import keys
from prism_rl.gym_env import NO_STIFFNESS
from prism_rl.sim import Scenario

ENV_ID = "prism_rl/CrowdNav-v0"


def _check_env(env):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")  # unbounded relative positions: by design
        check_env(env)


@pytest.mark.parametrize("kwargs", [{}, {"privileged_info": True}, {"setting": "less_crowded", "privileged_info": True},
                                    {"action_space": "continuous"}])
def test_check_env_passes(kwargs):
    env = gymnasium.make(ENV_ID, **kwargs)
    _check_env(env.unwrapped)
    env.close()


def test_make_reset_step_stay_in_spaces():
    env = gymnasium.make(ENV_ID, setting="less_crowded")
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs) and np.isfinite(reward)
    env2 = gymnasium.make(ENV_ID, setting="less_crowded")
    np.testing.assert_array_equal(env.reset(seed=0)[0]["robot"], env2.reset(seed=0)[0]["robot"])
    env.close(), env2.close()


def _episode_ids(env, episodes):
    ids = []
    for _ in range(episodes):
        _, info = env.reset()
        ids.append(info["agents_id"].copy())
    return ids


def test_seeded_reset_reproduces_agent_ids():
    env = gymnasium.make(ENV_ID, privileged_info=True).unwrapped
    _, info = env.reset(seed=123)
    first = [info["agents_id"].copy()] + _episode_ids(env, 2)
    _, info = env.reset(seed=123)
    again = [info["agents_id"].copy()] + _episode_ids(env, 2)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    robot_ids = [ids[0] for ids in first]
    assert len(set(robot_ids)) == 3, f"ids must be new each episode, got robot ids {robot_ids}"
    for ids in first:  # stable within the episode's slots: consecutive, -1 padding
        valid = ids >= 0
        assert valid[0] and (ids[valid] == ids[0] + np.flatnonzero(valid)).all()
    env.close()


def test_info_holds_episode_stats_only_by_default():
    env = gymnasium.make(ENV_ID).unwrapped
    _, info = env.reset(seed=0)
    assert sorted(info) == sorted(keys.EPISODE_STATS)
    _, _, _, _, info = env.step(4)
    assert sorted(info) == sorted(keys.EPISODE_STATS)
    assert all(np.isfinite(info[name]) for name in keys.EPISODE_METRICS)
    env.close()


def test_privileged_info_is_finite_with_sentinels():
    alone = Scenario(robot_position=(0.0, 0.0), robot_heading=0.0, robot_goal=(3.0, 3.0),
                     human_positions=np.zeros((0, 2)), human_goals=np.zeros((0, 2)), human_stiffness=np.zeros(0),
                     boxes=np.zeros((0, 4)))
    env = gymnasium.make(ENV_ID, privileged_info=True, setting="less_crowded").unwrapped
    env.reset(options={"scenario": alone})
    _, _, _, _, info = env.step(4)
    assert info["min_human_distance"] == np.inf  # no human was ever present (CrowdNavEnv: NaN)
    assert (info["agents_stiffness"] == NO_STIFFNESS).all() and (info["agents_id"][1:] == -1).all()
    _, info = env.reset(seed=0)
    mu, valid = info["agents_stiffness"], info["agents_valid"]
    assert np.isfinite(mu).all() and mu[0] == NO_STIFFNESS and (mu[~valid] == NO_STIFFNESS).all()
    assert valid[1:].sum() >= 1 and ((mu[1:][valid[1:]] >= 0) & (mu[1:][valid[1:]] <= 1)).all()
    assert info["agents_position"].shape == (env.config.max_humans + 1, 2)
    env.close()


def test_bad_privileged_info_names_the_field():
    with pytest.raises(ValueError, match="privileged_info='yes' must be True or False"):
        gymnasium.make(ENV_ID, privileged_info="yes")


@pytest.mark.slow
def test_stable_baselines3_ppo_trains_on_it():
    sb3 = pytest.importorskip("stable_baselines3")
    import torch
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    from stable_baselines3.common.env_util import make_vec_env

    sb3_check_env(gymnasium.make(ENV_ID).unwrapped, warn=False)
    vec = make_vec_env(ENV_ID, n_envs=2, seed=0)
    model = sb3.PPO("MultiInputPolicy", vec, n_steps=256, batch_size=128, n_epochs=2, seed=0, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=3072)
    assert model.num_timesteps >= 3072
    after = list(model.policy.parameters())
    assert all(torch.isfinite(p).all() for p in after)
    assert any(not torch.equal(a, b) for a, b in zip(before, after)), "PPO did not update the policy"
    obs = vec.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (2,) and ((0 <= action) & (action < 9)).all()
    vec.close()
