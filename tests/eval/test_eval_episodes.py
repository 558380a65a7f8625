"""Batched evaluation on a fixed scenario list: every policy plays exactly the same episodes."""

from __future__ import annotations

import numpy as np
import pytest

from prism_rl.envs import make_env
from prism_rl.eval.episodes import make_eval_scenarios, run_episodes, summarize
from prism_rl.eval.policies import GoalSeekingPolicy, RandomPolicy
from prism_rl.sim import make_config

# short episodes: 1.5 s time limit (15 steps)
ENV = {"setting": "train", "time_limit": 1.5}


def _config():
    return make_config("train", time_limit=1.5)


def test_scenarios_are_a_fixed_function_of_the_seed():
    cfg = _config()
    a, b = make_eval_scenarios(cfg, 4, 11), make_eval_scenarios(cfg, 6, 11)
    assert [s.seed for s in a] == [s.seed for s in b[:4]]  # a longer list starts with the shorter one
    np.testing.assert_array_equal(a[2].boxes, b[2].boxes)
    assert [s.seed for s in make_eval_scenarios(cfg, 4, 12)] != [s.seed for s in a]
    with pytest.raises(ValueError, match="episodes=0 must be an int >= 1"):
        make_eval_scenarios(cfg, 0, 11)


def _play(policy, n_episodes=7, num_envs=3, **kw):
    scenarios = make_eval_scenarios(_config(), n_episodes, 11)
    env = make_env(ENV, num_envs=num_envs, seed=0, scenarios=scenarios)
    try:
        return run_episodes(env, policy, n_episodes, metadata={"policy": "x", "setting": "train", "seed": 0}, **kw), scenarios
    finally:
        env.close()


def test_each_scenario_is_played_once_and_paired_across_policies():
    cfg = _config()
    goal, scenarios = _play(GoalSeekingPolicy(cfg))
    rand, _ = _play(RandomPolicy(9, seed=4), num_envs=4)  # another policy, another batch size
    assert [r["episode"] for r in goal] == list(range(7))
    assert [r["scenario_seed"] for r in goal] == [s.seed for s in scenarios] == [r["scenario_seed"] for r in rand]
    assert [r["num_humans"] for r in goal] == [s.num_humans for s in scenarios]
    for r in goal + rand:
        assert r["success"] + r["collision_human"] + r["collision_obstacle"] + r["timeout"] == 1
        assert r["outcome"] in ("success", "collision_human", "collision_obstacle", "timeout")
        assert 0.0 < r["nav_time"] <= 1.5 + 1e-6
        assert r["policy"] == "x" and r["setting"] == "train"
    # the random policy barely moves: it never reaches a goal 5-6 m away within 1.5 s
    assert summarize(rand)["success"] == 0.0
    timeouts = [r for r in rand if r["timeout"]]
    assert timeouts and all(r["nav_time"] == pytest.approx(1.5) for r in timeouts)


def test_goal_seeker_records_are_deterministic():
    cfg = _config()
    a, _ = _play(GoalSeekingPolicy(cfg), n_episodes=4, num_envs=2)
    b, _ = _play(GoalSeekingPolicy(cfg), n_episodes=4, num_envs=2)
    assert a == b
    assert any(r["path_length"] > 0.0 for r in a)  # it turns toward the goal, then drives


def test_bad_env_and_step_cap():
    env = make_env(ENV, num_envs=2, seed=0)
    with pytest.raises(ValueError, match=r"needs an env replaying a scenario list"):
        run_episodes(env, RandomPolicy(), 2)
    env.close()
    with pytest.raises(ValueError, match="replays 7 scenarios, fewer than num_episodes=8"):
        scenarios = make_eval_scenarios(_config(), 7, 11)
        env = make_env(ENV, num_envs=2, seed=0, scenarios=scenarios)
        try:
            run_episodes(env, RandomPolicy(), 8)
        finally:
            env.close()
    with pytest.raises(RuntimeError, match=r"7 of 7 episodes did not end within max_batched_steps=3"):
        _play(RandomPolicy(), max_batched_steps=3)
