"""Scenario sampling: counts per setting, placement invariants, bounded failure, determinism."""

import numpy as np
import pytest
import torch

from prism_rl.sim import SETTINGS, PlacementError, Scenario, make_config, sample_scenario
from prism_rl.sim.geometry import box_gap, point_box_distance


@pytest.mark.parametrize("setting", list(SETTINGS))
def test_counts_and_placement_invariants(setting):
    cfg = make_config(setting)
    rng = np.random.default_rng(7)
    half = cfg.arena_size / 2
    for _ in range(25):
        sc = sample_scenario(rng, cfg)
        assert cfg.num_humans[0] <= sc.num_humans <= cfg.num_humans[1]
        assert cfg.num_boxes[0] <= sc.num_boxes <= cfg.num_boxes[1]
        assert np.all(np.abs(sc.boxes[:, :2]) + sc.boxes[:, 2:] <= half + 1e-9), "boxes inside the arena"
        for b in range(sc.num_boxes):  # never overlapping
            others = np.delete(sc.boxes, b, axis=0)
            if len(others):
                assert box_gap(sc.boxes[b], others).min() >= -1e-9
        d = np.linalg.norm(sc.robot_goal - sc.robot_position)
        assert cfg.goal_distance[0] - 1e-9 <= d <= cfg.goal_distance[1] + 1e-9
        for point in (sc.robot_position, sc.robot_goal):
            if sc.num_boxes:
                assert point_box_distance(point, sc.boxes).min() >= cfg.robot_box_clearance
            assert np.all(np.abs(point) <= half - cfg.robot_box_clearance)
        if sc.num_humans:
            clear = cfg.human_radius
            assert np.all(np.abs(sc.human_positions) <= half - clear)
            assert np.all(np.abs(sc.human_goals) <= half - clear)
            if sc.num_boxes:
                assert point_box_distance(sc.human_positions, sc.boxes).min() >= clear
                assert point_box_distance(sc.human_goals, sc.boxes).min() >= clear
            gaps = np.linalg.norm(sc.human_positions[:, None] - sc.human_positions[None], axis=-1)
            gaps[np.diag_indices(sc.num_humans)] = np.inf
            assert gaps.min() >= 2 * cfg.human_radius
            assert np.all((0 <= sc.human_stiffness) & (sc.human_stiffness <= 1))


def test_sampler_is_deterministic():
    cfg = make_config("train")
    a = sample_scenario(np.random.default_rng(3), cfg)
    b = sample_scenario(np.random.default_rng(3), cfg)
    for name in ("robot_position", "robot_goal", "human_positions", "human_goals", "human_stiffness", "boxes"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.seed == b.seed and a.robot_heading == b.robot_heading


def test_infeasible_density_raises_clearly():
    cfg = make_config("train", num_boxes=(60, 60))
    with pytest.raises(PlacementError, match="num_boxes"):
        sample_scenario(np.random.default_rng(0), cfg)


def test_robot_visible_fraction_draws_per_human():
    cfg = make_config("more_crowded", robot_visible_fraction=0.2)
    rng = np.random.default_rng(0)
    seen = np.concatenate([sample_scenario(rng, cfg).human_sees_robot for _ in range(30)])
    assert 0.1 < seen.mean() < 0.3


def test_scenario_validates_shapes():
    with pytest.raises(ValueError, match="human_goals"):
        Scenario(robot_position=(0, 0), robot_heading=0.0, robot_goal=(1, 1), human_positions=[[1, 1]],
                 human_goals=[[1, 1], [2, 2]], human_stiffness=[0.5], boxes=np.zeros((0, 4)))
    with pytest.raises(ValueError, match="human_stiffness"):
        Scenario(robot_position=(0, 0), robot_heading=0.0, robot_goal=(1, 1), human_positions=[[1, 1]],
                 human_goals=[[1, 1]], human_stiffness=[1.5], boxes=np.zeros((0, 4)))


def _fields(**over):
    values = dict(robot_position=(0.0, 0.0), robot_heading=0.0, robot_goal=(3.0, 3.0),
                  human_positions=[[2.0, -2.0]], human_goals=[[-2.0, 2.0]], human_stiffness=[0.5],
                  boxes=[[-3.0, -3.0, 0.5, 0.5]])
    values.update(over)
    return values


NAN, INF = float("nan"), float("inf")

#: (field overrides, the message must contain): refused by ``Scenario(...)`` itself
BAD_SCENARIOS = [
    ({"robot_position": (NAN, 0.0)}, "Scenario.robot_position must be finite, got [nan, 0.0]"),
    ({"robot_position": (INF, 0.0)}, "Scenario.robot_position must be finite"),
    ({"robot_goal": (0.0, NAN)}, "Scenario.robot_goal must be finite"),
    ({"robot_heading": NAN}, "Scenario.robot_heading=nan must be a finite number"),
    ({"robot_heading": "north"}, "Scenario.robot_heading='north' must be a finite number"),
    ({"human_stiffness": [NAN]}, "Scenario.human_stiffness must be finite"),
    ({"human_goals": [[INF, 0.0]]}, "Scenario.human_goals must be finite"),
    ({"human_positions": [2.0, -2.0, 1.0, 1.0]}, "Scenario.human_positions must have shape [H, 2], got [4]"),
    ({"human_positions": [[2.0, -2.0, 1.0]]}, "Scenario.human_positions must have shape [H, 2], got [1, 3]"),
    ({"boxes": [[0.0, 0.0, 1.0]]}, "Scenario.boxes must have shape [B, 4], got [1, 3]"),
    ({"boxes": [[0.0, 0.0, -1.0, 1.0]]}, "Scenario.boxes: half_width and half_height (columns 2 and 3) must be > 0"),
    ({"human_sees_robot": [True, False]}, "Scenario.human_sees_robot must have shape [1] (one flag per human)"),
    ({"seed": -1}, "Scenario.seed=-1 must be an integer >= 0"),
]


@pytest.mark.parametrize("over, message", BAD_SCENARIOS, ids=[str(o) for o, _ in BAD_SCENARIOS])
def test_scenario_refuses_bad_values_naming_the_field(over, message):
    with pytest.raises(ValueError) as err:
        Scenario(**_fields(**over))
    assert message in str(err.value)


#: (field overrides, the message must contain): refused by the env that would replay it
UNPLAYABLE = [
    ({"robot_position": (4.4, 0.0)}, "scenarios[1].robot_position=[4.4, 0.0] lies outside the arena (the robot's "
                                     "centre must have |x|, |y| <= 4.32 = arena_size / 2 - 0.18)"),
    ({"robot_goal": (0.0, -5.0)}, "scenarios[1].robot_goal=[0.0, -5.0] lies outside the arena"),
    ({"human_positions": [[2.0, 9.0]]}, "scenarios[1].human_positions[0]=[2.0, 9.0] lies outside the arena"),
    ({"human_goals": [[-20.0, 2.0]]}, "scenarios[1].human_goals[0]=[-20.0, 2.0] lies outside the arena"),
    ({"human_positions": [[-3.0, -3.0]]}, "scenarios[1].human_positions[0]=[-3.0, -3.0] overlaps a box"),
    ({"robot_position": (-3.2, -2.4)}, "scenarios[1].robot_position=[-3.2, -2.4] overlaps a box"),
    ({"boxes": [[4.0, 0.0, 1.0, 1.0]]}, "scenarios[1].boxes[0]=[4.0, 0.0, 1.0, 1.0] reaches outside the arena"),
    ({"human_positions": [[3.0, float(y)] for y in np.linspace(-3.5, 3.5, 15)], "human_goals": np.zeros((15, 2)),
      "human_stiffness": np.full(15, 0.5)}, "scenarios[1].human_positions: 15 humans, but the env has max_humans=14"),
    ({"boxes": [[-3.0, y, 0.2, 0.2] for y in np.linspace(-3.0, 3.0, 13)]},
     "scenarios[1].boxes: 13 boxes, but the env holds at most num_boxes[1]=12"),
]


@pytest.mark.parametrize("over, message", UNPLAYABLE, ids=[str(o)[:60] for o, _ in UNPLAYABLE])
def test_env_refuses_scenarios_it_cannot_play_before_any_step(over, message):
    from prism_rl.envs import CrowdNavEnv

    good, bad = Scenario(**_fields()), Scenario(**_fields(**over))
    with pytest.raises(ValueError) as err:
        CrowdNavEnv(num_envs=1, scenarios=[good, bad])
    assert message in str(err.value)
    env = CrowdNavEnv(num_envs=1, scenarios=[good])  # the valid one plays, with finite observations
    td = env.reset()
    assert torch.isfinite(td["observation", "robot"]).all()
    env.close()
