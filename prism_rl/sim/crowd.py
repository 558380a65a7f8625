"""ORCA pedestrians with per-person social stiffness, batched over envs (pyrvo / RVO2 2.0.3).

Each env owns one RVO2 simulator per episode (obstacles cannot be removed once processed). The
robot is an extra ORCA agent in that simulator whose position and velocity are overwritten every
step with the robot's actual state, so humans avoid it as a reciprocal agent. Humans that do not
see the robot (``Scenario.human_sees_robot`` False) take their velocities from a second simulator
without the robot; both simulators are kept in sync. State arrays are batch-first ``[N, K, ...]``.

Stiffness mapping (paper eq. 5, ``Phi(mu) = mu * Phi_cautious + (1 - mu) * Phi_aggressive``):
time horizon (agents and obstacles) ``cfg.time_horizon``, safety buffer ``cfg.safety_buffer`` (added
to the human's ORCA radius ``cfg.human_radius``) and neighbour range ``cfg.neighbor_dist``.
"""

from __future__ import annotations

import numpy as np
import pyrvo

from prism_rl.sim.config import SimConfig, lerp
from prism_rl.sim.geometry import clear_of_boxes
from prism_rl.sim.scenario import Scenario, sample_circle_point, wall_boxes


def orca_parameters(cfg: SimConfig, mu) -> dict[str, np.ndarray]:
    """ORCA parameters for stiffness ``mu`` (scalar or array), each interpolated linearly."""
    mu = np.asarray(mu, dtype=float)
    return {
        "time_horizon": lerp(cfg.time_horizon, mu),
        "time_horizon_obst": lerp(cfg.time_horizon, mu),
        "radius": cfg.human_radius + lerp(cfg.safety_buffer, mu),
        "neighbor_dist": lerp(cfg.neighbor_dist, mu),
    }


def _box_polygon(box) -> list[tuple[float, float]]:
    cx, cy, hw, hh = (float(v) for v in box)
    return [(cx - hw, cy - hh), (cx + hw, cy - hh), (cx + hw, cy + hh), (cx - hw, cy + hh)]  # CCW


class Crowd:
    """The humans of ``num_envs`` arenas.

    Attributes (``K = cfg.max_humans``):
        position, velocity, goal: ``[N, K, 2]`` arena frame (zero for absent slots).
        stiffness: ``[N, K]`` mu (NaN for absent slots).
        sees_robot: ``[N, K]`` bool, the human reacts to the robot (False for absent slots).
        present: ``[N, K]`` bool.
        sims: per env, the RVO2 simulator with the robot as agent ``num_humans[i]``.
    """

    def __init__(self, cfg: SimConfig, num_envs: int):
        self.cfg = cfg
        n, k = num_envs, cfg.max_humans
        self.position = np.zeros((n, k, 2))
        self.velocity = np.zeros((n, k, 2))
        self.goal = np.zeros((n, k, 2))
        self.stiffness = np.full((n, k), np.nan)
        self.sees_robot = np.zeros((n, k), dtype=bool)
        self.present = np.zeros((n, k), dtype=bool)
        self.num_humans = np.zeros(n, dtype=np.int64)
        self.window = max(1, int(round(cfg.stuck_window / cfg.dt)))
        self.speed_history = np.zeros((n, k, self.window))
        self.steps_since_goal = np.zeros((n, k), dtype=np.int64)
        self.sims: list = [None] * n
        self.blind_sims: list = [None] * n
        self.blind: list[np.ndarray] = [np.zeros(0, dtype=np.int64)] * n
        self.boxes: list[np.ndarray] = [np.zeros((0, 4))] * n
        self.rngs: list[np.random.Generator | None] = [None] * n

    # ------------------------------------------------------------------ reset
    def _make_sim(self, scenario: Scenario, with_robot: bool):
        cfg = self.cfg
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(cfg.dt)
        params = orca_parameters(cfg, scenario.human_stiffness)
        for j in range(scenario.num_humans):
            sim.add_agent(
                tuple(scenario.human_positions[j].tolist()),
                float(params["neighbor_dist"][j]),
                cfg.human_max_neighbors,
                float(params["time_horizon"][j]),
                float(params["time_horizon_obst"][j]),
                float(params["radius"][j]),
                cfg.human_max_speed,
            )
        if with_robot:
            # the robot: a reciprocal agent for the humans; it plans nothing itself (no neighbours)
            sim.add_agent(tuple(scenario.robot_position.tolist()), 0.0, 0, 1.0, 1.0, cfg.robot_radius, cfg.v_max)
        for box in np.concatenate([scenario.boxes, wall_boxes(cfg)]):
            sim.add_obstacle(_box_polygon(box))
        sim.process_obstacles()
        return sim

    def reset(self, i: int, scenario: Scenario) -> None:
        """Start env ``i``'s crowd from ``scenario`` (new RVO2 simulators)."""
        h = scenario.num_humans
        self.num_humans[i] = h
        self.present[i] = False
        self.present[i, :h] = True
        for arr in (self.position, self.velocity, self.goal):
            arr[i] = 0.0
        self.position[i, :h] = scenario.human_positions
        self.goal[i, :h] = scenario.human_goals
        self.stiffness[i] = np.nan
        self.stiffness[i, :h] = scenario.human_stiffness
        self.sees_robot[i] = False
        self.sees_robot[i, :h] = scenario.human_sees_robot
        self.speed_history[i] = 0.0
        self.steps_since_goal[i] = 0
        self.boxes[i] = scenario.boxes
        self.rngs[i] = np.random.default_rng(scenario.seed)
        self.sims[i] = self._make_sim(scenario, with_robot=True)
        blind = np.flatnonzero(~scenario.human_sees_robot)
        self.blind[i] = blind
        self.blind_sims[i] = self._make_sim(scenario, with_robot=False) if len(blind) else None

    # ------------------------------------------------------------------- step
    def preferred_velocity(self) -> np.ndarray:
        """``[N, K, 2]``: toward the goal at ``human_max_speed``, slowing to arrive exactly."""
        to_goal = self.goal - self.position
        dist = np.linalg.norm(to_goal, axis=-1, keepdims=True)
        speed = np.minimum(self.cfg.human_max_speed, dist / self.cfg.dt)
        return np.where(dist > 1e-9, to_goal / np.maximum(dist, 1e-9) * speed, 0.0)

    def step(self, robot_position: np.ndarray, robot_velocity: np.ndarray, envs: np.ndarray) -> None:
        """Advance the crowds of ``envs`` by one ``dt``.

        Args:
            robot_position: ``[N, 2]`` robot positions at the start of the step.
            robot_velocity: ``[N, 2]`` the robot's world-frame velocity during the step.
            envs: indices of the envs to advance.
        """
        pref = self.preferred_velocity().tolist()  # one conversion for all envs (pyrvo takes lists)
        robot_p, robot_v = robot_position.tolist(), robot_velocity.tolist()
        for i in np.asarray(envs).tolist():
            h = int(self.num_humans[i])
            sim = self.sims[i]
            pref_i = pref[i]
            rv = robot_v[i]
            sim.set_agent_position(h, robot_p[i])
            sim.set_agent_velocity(h, rv)
            sim.set_agent_pref_velocity(h, rv)
            set_pref = sim.set_agent_pref_velocity
            for j in range(h):
                set_pref(j, pref_i[j])
            sim.do_step()
            if h:
                get_p, get_v = sim.get_agent_position, sim.get_agent_velocity
                state = []
                for j in range(h):
                    p, v = get_p(j), get_v(j)
                    state.append((p.x, p.y, v.x, v.y))
                state = np.asarray(state)
                self.position[i, :h] = state[:, :2]
                self.velocity[i, :h] = state[:, 2:]
            blind_sim = self.blind_sims[i]
            if blind_sim is not None:
                self._step_blind(i, blind_sim, sim, pref_i)
        self._update_goals(envs)

    def _step_blind(self, i, blind_sim, sim, pref_i) -> None:
        """Humans blind to the robot move as if it were absent; both simulators resynchronise."""
        h = int(self.num_humans[i])
        blind = self.blind[i]
        # the blind simulator holds every human's pre-step state (synchronised last step)
        for j in range(h):
            blind_sim.set_agent_pref_velocity(j, pref_i[j])
        blind_sim.do_step()
        for j in blind:
            p = blind_sim.get_agent_position(int(j))
            v = blind_sim.get_agent_velocity(int(j))
            self.position[i, j] = (p.x, p.y)
            self.velocity[i, j] = (v.x, v.y)
            sim.set_agent_position(int(j), (p.x, p.y))
            sim.set_agent_velocity(int(j), (v.x, v.y))
        seeing = np.setdiff1d(np.arange(h), blind)
        for j in seeing:
            blind_sim.set_agent_position(int(j), tuple(self.position[i, j].tolist()))
            blind_sim.set_agent_velocity(int(j), tuple(self.velocity[i, j].tolist()))

    def _update_goals(self, envs: np.ndarray) -> None:
        """New goals on arrival and when stuck (mean speed below ``stuck_speed`` over the window)."""
        cfg = self.cfg
        speed = np.linalg.norm(self.velocity, axis=-1)
        self.speed_history = np.roll(self.speed_history, -1, axis=-1)
        self.speed_history[..., -1] = speed
        self.steps_since_goal += 1
        arrived = np.linalg.norm(self.goal - self.position, axis=-1) < cfg.human_goal_tolerance
        stuck = (self.steps_since_goal >= self.window) & (self.speed_history.mean(-1) < cfg.stuck_speed)
        mask = np.zeros_like(self.present)
        mask[envs] = True
        for i, j in zip(*np.nonzero((arrived | stuck) & self.present & mask)):
            self.goal[i, j] = self._new_goal(i, self.position[i, j])
            self.steps_since_goal[i, j] = 0

    def _new_goal(self, i: int, current: np.ndarray) -> np.ndarray:
        """A free circle-crossing point across the arena (uniform free point as a fallback)."""
        cfg, rng, boxes = self.cfg, self.rngs[i], self.boxes[i]
        half = cfg.arena_size / 2
        clear = cfg.human_radius + cfg.human_box_clearance
        cands = np.concatenate(
            [sample_circle_point(rng, cfg, cfg.human_tries), rng.uniform(-half, half, (cfg.human_tries, 2))]
        )
        ok = np.all(np.abs(cands) <= half - clear, axis=-1)
        if len(boxes):
            ok &= clear_of_boxes(cands, boxes, clear)
        far = ok & (np.linalg.norm(cands - current, axis=-1) >= cfg.circle_radius)
        idx = np.flatnonzero(far if far.any() else ok)
        return cands[idx[0]] if len(idx) else current.copy()
