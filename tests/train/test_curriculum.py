"""``curriculum``: the training env's goal distance and visibility start easier and reach the env's own
values linearly over ``curriculum.frames`` (:class:`prism_rl.train.config.CurriculumConfig`,
:meth:`prism_rl.envs.CrowdNavEnv.set_scenario_fields`)."""

from __future__ import annotations

import numpy as np
import pytest

from prism_rl.envs import CrowdNavEnv
from prism_rl.sim import make_config
from prism_rl.train.config import CurriculumConfig
from prism_rl.train.ppo import PolicyTrainer
from prism_rl.validation import ConfigError

from tests.train.test_policy_training import FakeCrowdEnv, tiny_config

PAPER = make_config("train", regime="paper")  # goals 7-9 m, 20 % of the humans react to the robot


def test_values_move_linearly_from_the_start_to_the_env():
    cur = CurriculumConfig(frames=1000, goal_distance=(5.0, 6.0), robot_visible_fraction=1.0)
    assert cur.values(0, PAPER) == {"goal_distance": (5.0, 6.0), "robot_visible_fraction": 1.0}
    half = cur.values(500, PAPER)
    assert half["goal_distance"] == pytest.approx((6.0, 7.5)) and half["robot_visible_fraction"] == pytest.approx(0.6)
    assert cur.values(1000, PAPER) == cur.values(10**9, PAPER) == {"goal_distance": (7.0, 9.0),
                                                                    "robot_visible_fraction": pytest.approx(0.2)}
    only_goal = CurriculumConfig(frames=10, goal_distance=(5.0, 6.0))
    assert set(only_goal.values(3, PAPER)) == {"goal_distance"}
    assert CurriculumConfig().values(0, PAPER) == {} and not CurriculumConfig(frames=10).enabled


@pytest.mark.parametrize("values, message", [
    ({"frames": -1}, "curriculum.frames=-1"),
    ({"frames": 10, "goal_distance": [6.0, 5.0]}, "curriculum.goal_distance"),
    ({"frames": 10, "robot_visible_fraction": 1.5}, "curriculum.robot_visible_fraction=1.5"),
])
def test_bad_values_name_the_field(values, message):
    with pytest.raises(ConfigError, match=message.replace(".", r"\.").replace("[", r"\[")):
        tiny_config(curriculum=values)


def test_a_start_the_arena_cannot_hold_is_refused_before_any_work():
    with pytest.raises(ConfigError, match=r"curriculum\.goal_distance"):
        tiny_config(curriculum={"frames": 10, "goal_distance": [40.0, 50.0]})


def test_a_curriculum_needs_the_training_envs_in_this_process():
    with pytest.raises(ConfigError, match=r"curriculum\.frames=10 needs collector=sync"):
        tiny_config(curriculum={"frames": 10, "goal_distance": [5.0, 6.0]}, collector="async", collector_workers=1)


def test_the_env_draws_its_next_episodes_from_the_new_values():
    env = CrowdNavEnv(num_envs=3, setting="train", seed=0, regime="paper")
    env.reset()
    first = [s.robot_goal - s.robot_position for s in env.current_scenarios]
    assert all(7.0 - 1e-6 <= np.linalg.norm(d) <= 9.0 + 1e-6 for d in first)
    env.set_scenario_fields(goal_distance=[5.0, 5.5], robot_visible_fraction=1.0)
    assert env.config.goal_distance == (5.0, 5.5) and env.world.cfg is env.config
    env.reset()
    for s in env.current_scenarios:
        assert 5.0 - 1e-6 <= np.linalg.norm(s.robot_goal - s.robot_position) <= 5.5 + 1e-6
        assert s.human_sees_robot.all()
    with pytest.raises(ConfigError, match="time_limit: not a field a running env can change"):
        env.set_scenario_fields(time_limit=10.0)
    with pytest.raises(ConfigError, match="robot_visible_fraction"):
        env.set_scenario_fields(robot_visible_fraction=2.0)
    assert env.config.robot_visible_fraction == 1.0  # a refused change leaves the config as it was
    env.close()


class _RecordingEnv(FakeCrowdEnv):
    """A training env with CrowdNavEnv's scenario fields, recording every change."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.config, self.changes = PAPER, []

    def set_scenario_fields(self, **values):
        self.changes.append(values)


def test_the_trainer_moves_the_training_env_and_logs_the_values(tmp_path):
    envs = []

    def factory(num_envs, seed, device, env_cfg):
        envs.append(_RecordingEnv(num_envs=num_envs, seed=seed, device=device))
        return envs[-1]

    cfg = tiny_config(total_frames=192, curriculum={"frames": 128, "goal_distance": [5.0, 6.0],
                                                    "robot_visible_fraction": 1.0})
    with PolicyTrainer(cfg, tmp_path, factory) as trainer:
        metrics = trainer.train()
    training = [e for e in envs if e.changes]
    assert len(training) == 1  # the training env only: the probe and the evaluation envs are left alone
    lows = [c["goal_distance"][0] for c in training[0].changes]
    assert lows == pytest.approx([5.0, 6.0, 7.0, 7.0])  # 5 -> 7 m at frames 0 (setup), 64, 128, 192 (of 128)
    assert metrics["curriculum/goal_distance_hi"] == pytest.approx(9.0)
    assert metrics["curriculum/robot_visible_fraction"] == pytest.approx(0.2)


def test_a_curriculum_needs_an_env_that_can_change(tmp_path):
    from tests.train.test_policy_training import fake_env_factory

    cfg = tiny_config(curriculum={"frames": 128, "goal_distance": [5.0, 6.0]})
    with pytest.raises(ValueError, match="curriculum.frames=128 needs a training env with set_scenario_fields"):
        PolicyTrainer(cfg, tmp_path, fake_env_factory)
    assert not (tmp_path / "config.json").exists()
