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


def _same_info(a, b):
    """The infos hold the same keys and values (SyncVectorEnv stores numpy bools in object arrays)."""
    return set(a) == set(b) and all(np.array_equal(np.asarray(a[k]), np.asarray(b[k]).astype(np.asarray(a[k]).dtype))
                                    for k in a)


def test_make_vec_with_the_vector_entry_point_matches_sync_vectorisation():
    """gymnasium's vector checks: the batched-simulator vector env is a VectorEnv whose spaces batch the
    single env's, whose outputs lie in them, and which plays exactly the episodes SyncVectorEnv plays over
    the single env (autoresets included), with seeded resets reproducible."""
    from gymnasium.utils.env_checker import data_equivalence
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.vector.utils import batch_space

    n, kw = 3, {"setting": "train", "time_limit": 3.0}
    vec = gymnasium.make_vec("prism_rl/CrowdNav-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)
    sync = gymnasium.make_vec("prism_rl/CrowdNav-v0", num_envs=n, vectorization_mode="sync", **kw)
    try:
        assert isinstance(vec, VectorEnv) and type(vec).__name__ == "CrowdNavVectorEnv"
        assert vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP == sync.metadata["autoreset_mode"]
        assert vec.single_observation_space == sync.single_observation_space
        assert vec.observation_space == batch_space(vec.single_observation_space, n) == sync.observation_space
        assert vec.action_space == sync.action_space
        first = vec.reset(seed=5)
        other = sync.reset(seed=5)
        assert vec.observation_space.contains(first[0])
        assert data_equivalence(first[0], other[0]) and _same_info(first[1], other[1])
        vec.action_space.seed(0)
        ends = 0
        for _ in range(120):
            actions = vec.action_space.sample()
            a, b = vec.step(actions), sync.step(actions)
            assert vec.observation_space.contains(a[0])
            assert a[1].dtype == np.float64 and a[2].dtype == a[3].dtype == bool
            assert data_equivalence(a[:4], b[:4]) and _same_info(a[4], b[4])
            ends += int((a[2] | a[3]).sum())
        assert ends >= 3, "the rollout covers episode ends and autoresets"
        again = vec.reset(seed=5)
        assert data_equivalence(again[0], first[0])
        with pytest.raises(ValueError, match="actions must be 3 integers in"):
            vec.step(np.array([0, 1, 9]))
    finally:
        vec.close()
        sync.close()
