"""The headroom planner: robot rollouts match the env, ORCA predictions depend on mu, a head-on human
is avoided, and only the mu given differs between crowd models."""

import numpy as np
import pytest

from prism_rl.envs import CrowdNavEnv
from prism_rl.eval.episodes import run_episodes
from prism_rl.headroom.planner import (CrowdPredictor, DistanceField, MPCPlanner, PlannerConfig, robot_rollout,
                                       tracking_actions)
from prism_rl.headroom.probe import PlannerPolicy
from prism_rl.sim import Scenario, make_config

EMPTY = dict(num_humans=(1, 1), num_boxes=(0, 0))


def head_on(mu: float, seen: bool = True) -> Scenario:
    """Robot at (-2.5, 0) facing +x toward (2.5, 0); one human walking the same line the other way."""
    return Scenario(robot_position=[-2.5, 0.0], robot_heading=0.0, robot_goal=[2.5, 0.0],
                    human_positions=[[2.5, 0.0]], human_goals=[[-3.5, 0.0]], human_stiffness=[mu],
                    boxes=np.zeros((0, 4)), human_sees_robot=[seen], seed=3)


def play(model: str, mu: float, seen: bool = True, **planner):
    env = CrowdNavEnv(num_envs=1, setting="custom", seed=0, scenarios=[head_on(mu, seen)], **EMPTY)
    policy = PlannerPolicy(env, model, PlannerConfig(**planner))
    actions = []

    def record(td):
        td = policy(td)
        actions.append(int(td["action"][0]))
        return td

    rec = run_episodes(env, record, 1)[0]
    env.close()
    return rec, actions


def test_robot_rollout_matches_the_env():
    cfg = make_config("custom", **EMPTY)
    env = CrowdNavEnv(num_envs=1, setting="custom", seed=0, scenarios=[head_on(0.5)], **EMPTY)
    env.reset()
    w = env.world
    acts = tracking_actions(cfg, 0.0, 0.0, np.array([[0.5, 0.4]]), 15)
    _, _, end, v, _, theta = robot_rollout(cfg, w.robot_position[0], w.robot_heading[0], 0.0, 0.0, acts)
    for t in range(15):  # one home for the unicycle step (prism_rl.sim.dynamics): bit for bit the same
        w.step(acts[:, t])
        np.testing.assert_array_equal(w.robot_position[0], end[0, t])
        assert w.robot_v[0] == v[0, t]
    assert v[0, -1] == pytest.approx(0.5) and theta[0, -1] > 0
    env.close()


def test_distance_field_goes_around_a_wall_of_furniture():
    cfg = make_config("custom", **EMPTY)
    wall = np.array([[0.0, -1.0, 0.2, 3.6]])  # x = 0, y from -4.6 to 2.6: the way round is over the top
    field = DistanceField(cfg, wall, goal=[2.0, -2.0], resolution=0.1, clearance=0.1, penalty=4.0)
    start = np.array([-2.0, -2.0])
    assert field(start) > np.linalg.norm(start - [2.0, -2.0]) + 4.0  # the detour, not the 4 m straight line
    assert field.direction(start)[1] > 0.5  # head up, toward the gap
    assert field(np.array([2.0, -2.0])) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("mu", [0.0, 1.0])
def test_orca_prediction_depends_on_mu(mu):
    cfg = make_config("custom", **EMPTY)
    pred = CrowdPredictor(cfg, np.zeros((0, 4)), 1, blind=np.zeros(0, int), tiles=1, spacing=30.0)
    robot = np.linspace([-1.5, 0.0], [0.5, 0.0], 21)[None]  # the robot walks toward the human
    vel = np.full((1, 20, 2), [1.0, 0.0]) * 0.5
    args = ([[1.5, 0.0]], [[-0.5, 0.0]], [[-3.5, 0.0]], robot[:, :-1], vel)
    pred.set_stiffness([0.5])
    nominal = pred.predict(*map(np.asarray, args))
    pred.set_stiffness([mu])
    styled = pred.predict(*map(np.asarray, args))
    pred.set_stiffness([0.5])
    again = pred.predict(*map(np.asarray, args))
    np.testing.assert_array_equal(nominal, again)  # the predictor is reset from the state each call
    assert np.abs(styled - nominal).max() > 0.01


@pytest.mark.parametrize("mu", [0.0, 0.5, 1.0])
def test_planner_avoids_a_head_on_human(mu):
    rec, _ = play("true", mu)  # the crowd model is exact: the planner must get past
    assert rec["outcome"] == "success", rec
    assert rec["min_human_distance"] > 0.0
    if mu == 0.5:  # the nominal model is exact here too
        rec, _ = play("nominal", mu)
        assert rec["outcome"] == "success", rec


@pytest.mark.parametrize("mu,differ", [(0.0, True), (1.0, True), (0.5, False)])
def test_true_and_nominal_differ_only_through_mu(mu, differ):
    _, true_actions = play("true", mu)
    _, nominal_actions = play("nominal", mu)
    assert (true_actions != nominal_actions) is differ


def test_bad_planner_config_names_the_field():
    with pytest.raises(ValueError, match="planner.prediction='psychic' unknown; allowed: per_candidate, shared"):
        PlannerConfig(prediction="psychic").validate()
    with pytest.raises(ValueError, match="planner.replan_every=30 must be <= planner.horizon=20"):
        PlannerConfig(replan_every=30).validate()
    with pytest.raises(ValueError, match=r"planner.discount=0.0 must be in \(0, 1\]"):
        PlannerConfig(discount=0).validate()
    with pytest.raises(ValueError, match="planner.horizon=2.5 must be an integer"):
        PlannerConfig(horizon=2.5).validate()
    with pytest.raises(ValueError, match="planner.grid_resolution=nan must be finite"):
        PlannerConfig(grid_resolution=float("nan")).validate()
    with pytest.raises(ValueError) as err:  # every bad range in one message
        PlannerConfig(v_targets=(), field_blocked=2.0, grid_resolution=5.0).validate()
    for part in ("planner.v_targets=() must be a non-empty list", "planner.grid_resolution=5.0 must be in [0.01, 1]",
                 "planner.field_blocked=2.0 must be >= planner.field_penalty=4"):
        assert part in str(err.value), part


def test_bad_headroom_config_names_every_field_before_any_work():
    from prism_rl.headroom.probe import HeadroomConfig

    with pytest.raises(ValueError) as err:
        HeadroomConfig.from_dict({"crowd_model": "psychic", "episodes": 0, "eval_seed": -1,
                                  "env": {"setting": "train", "robot_visible_fraction": 1.5},
                                  "planner": {"discount": 2.0}})
    text = str(err.value)
    for part in ("crowd_model='psychic' unknown; allowed: true, nominal, constant_velocity, estimated",
                 "episodes=0 must be an integer >= 1", "eval_seed=-1 must be an integer >= 0",
                 "env.robot_visible_fraction=1.5", "planner.discount=2.0 must be in (0, 1]"):
        assert part in text, part
    with pytest.raises(ValueError, match=r"planner: unknown field\(s\) \['horizn'\] \(did you mean horizon\?\)"):
        HeadroomConfig.from_dict({"planner": {"horizn": 3}})
    with pytest.raises(ValueError, match=r"headroom: unknown field\(s\) \['episode'\]"):
        HeadroomConfig.from_dict({"episode": 3})
    with pytest.raises(ValueError, match="encoder_checkpoint='nowhere.pt': crowd_model=estimated needs an existing"):
        HeadroomConfig.from_dict({"crowd_model": "estimated", "encoder_checkpoint": "nowhere.pt"})
    with pytest.raises(ValueError, match="action_space='discrete'"):
        MPCPlanner(make_config("train", action_space="continuous"), PlannerConfig())


def test_a_finished_cell_is_kept_and_another_config_refused(tmp_path):
    from prism_rl.headroom.probe import run_cell

    cell = {"crowd_model": "constant_velocity", "episodes": 2, "num_envs": 2,
            "env": {"setting": "less_crowded", "num_humans": [1, 1]}}
    first = run_cell(cell, tmp_path)
    assert (tmp_path / "records.csv").is_file() and first["metrics"]["episodes"] == 2
    again = run_cell({**cell, "env": {**cell["env"], "regime": "default"}}, tmp_path)  # same SimConfig
    assert again["seconds"] == first["seconds"]  # read back, not re-run
    with pytest.raises(FileExistsError, match="another config"):
        run_cell({**cell, "episodes": 3}, tmp_path)


def test_unknown_visibility_predicts_the_priors_more_likely_label():
    from prism_rl.headroom.planner import predicted_blind

    blind = np.array([1, 3])
    known, unknown = PlannerConfig(visibility="known"), PlannerConfig(visibility="unknown")
    for fraction, expected in ((0.2, [0, 1, 2, 3, 4]), (0.49, [0, 1, 2, 3, 4]), (0.5, []), (1.0, [])):
        cfg = make_config("train", robot_visible_fraction=fraction)
        assert predicted_blind(cfg, known, blind, 5).tolist() == [1, 3]
        assert predicted_blind(cfg, unknown, blind, 5).tolist() == expected
    with pytest.raises(ValueError, match=r"planner.visibility='maybe'.*known, unknown"):
        PlannerConfig(visibility="maybe").validate()


def test_unknown_visibility_changes_the_plan_only_for_humans_it_mislabels():
    """A seeing human (who makes way) under a 0.2-visibility prior: `unknown` plans as if it were blind."""
    kw = dict(robot_visible_fraction=0.2)
    plans = {}
    for visibility in ("known", "unknown"):
        env = CrowdNavEnv(num_envs=1, setting="custom", seed=0, scenarios=[head_on(0.5, seen=True)], **EMPTY, **kw)
        planner = PlannerPolicy(env, "true", PlannerConfig(visibility=visibility)).planner
        env.reset()
        planner._start(env.world, 0)
        plans[visibility] = planner.plans[0].predictor.blind.tolist()
        env.close()
    assert plans == {"known": [], "unknown": [0]}
