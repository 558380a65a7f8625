"""Scenario sampling: counts per setting, placement invariants, bounded failure, determinism."""

import numpy as np
import pytest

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
