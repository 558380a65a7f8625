"""ORCA crowd: stiffness mapping read back from RVO2, robot awareness, goal refresh."""

import numpy as np
import pytest

from prism_rl.sim import Crowd, Scenario, World, make_config, orca_parameters


def _scenario(humans, goals, mu, sees=None, robot=(-3.0, -3.0), boxes=None):
    return Scenario(robot_position=robot, robot_heading=0.0, robot_goal=(3.0, 3.0), human_positions=humans,
                    human_goals=goals, human_stiffness=mu, boxes=np.zeros((0, 4)) if boxes is None else boxes,
                    human_sees_robot=sees)


def test_stiffness_mapping_read_back_from_rvo2():
    cfg = make_config("train")
    crowd = Crowd(cfg, 1)
    mu = [0.0, 0.5, 1.0]
    crowd.reset(0, _scenario([[-2, 0], [0, 0], [2, 0]], [[-2, 2], [0, 2], [2, 2]], mu))
    sim = crowd.sims[0]
    expected = {"time_horizon": [2.0, 6.0, 10.0], "radius": [0.3, 0.375, 0.45], "neighbor_dist": [2.0, 6.0, 10.0]}
    for j in range(3):
        assert sim.get_agent_time_horizon(j) == pytest.approx(expected["time_horizon"][j], abs=1e-6)
        assert sim.get_agent_time_horizon_obst(j) == pytest.approx(expected["time_horizon"][j], abs=1e-6)
        assert sim.get_agent_radius(j) == pytest.approx(expected["radius"][j], abs=1e-6)
        assert sim.get_agent_neighbor_dist(j) == pytest.approx(expected["neighbor_dist"][j], abs=1e-6)
        assert sim.get_agent_max_speed(j) == pytest.approx(cfg.human_max_speed, abs=1e-6)
    np.testing.assert_allclose(orca_parameters(cfg, 0.25)["radius"], 0.3375)


def _min_robot_distance(sees: bool) -> float:
    """A human walks straight at a robot driving straight at it; return their closest approach."""
    cfg = make_config("train")
    world = World(cfg, 1)
    try:
        world.reset([0], [_scenario([[2.0, 0.0]], [[-4.0, 0.0]], [1.0], sees=[sees], robot=(-2.0, 0.0))])
        world.robot_v[:] = 0.3
        closest = np.inf
        for _ in range(80):  # they would meet after 4 m / 0.8 m/s = 50 steps
            world.step(np.array([4]))  # keep velocity
            closest = min(closest, np.linalg.norm(world.crowd.position[0, 0] - world.robot_position[0]))
        return closest
    finally:
        world.close()


def test_humans_that_see_the_robot_avoid_it_and_blind_ones_do_not():
    cfg = make_config("train")
    contact = cfg.human_radius + cfg.robot_radius
    assert _min_robot_distance(sees=True) > contact
    assert _min_robot_distance(sees=False) < contact


def test_new_goal_on_arrival_and_stuck():
    cfg = make_config("train")
    crowd = Crowd(cfg, 1)
    # human 0 starts on its goal; human 1 is boxed in against a wall and cannot move
    box = np.array([[3.0, 0.0, 0.5, 2.0]])
    crowd.reset(0, _scenario([[0.0, 0.0], [4.1, 0.0]], [[0.0, 0.0], [4.1, 0.0001]], [0.5, 0.5], boxes=box))
    crowd.step(np.array([[-3.0, -3.0]]), np.zeros((1, 2)), np.array([0]))
    assert np.linalg.norm(crowd.goal[0, 0]) > 1.0, "arrival gives a new goal"
    crowd.goal[0, 1] = (4.1, 3.9)  # a reachable goal it is kept from by pinning its velocity to zero
    for _ in range(crowd.window - 1):
        crowd.position[0, 1] = (4.1, 0.0)
        crowd.velocity[0, 1] = 0.0
        crowd._update_goals(np.array([0]))
    np.testing.assert_allclose(crowd.goal[0, 1], (4.1, 3.9))
    crowd.velocity[0, 1] = 0.0
    crowd._update_goals(np.array([0]))
    assert not np.allclose(crowd.goal[0, 1], (4.1, 3.9)), "stuck for stuck_window gives a new goal"
