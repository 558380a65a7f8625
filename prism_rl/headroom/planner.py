"""A sampling-based model-predictive robot controller whose crowd model is ORCA with a given mu.

The headroom probe asks what knowing each pedestrian's social stiffness mu is worth to a robot that
plans with a good crowd model. This module is that planner; only the mu it is given differs between
crowd models (:data:`CROWD_MODELS`):

- ``true``: each human's true mu (privileged: the upper bound of what style knowledge is worth);
- ``nominal``: every human at ``nominal_mu`` (0.5): a good interaction model without style;
- ``constant_velocity``: no interaction model, humans keep their current velocity;
- ``estimated``: mu from the PRISM encoder's regression head (set by the caller, see
  :mod:`prism_rl.headroom.probe`).

Plan (every ``replan_every`` steps, per env):

1. **Candidates**: one action sequence per ``(v*, omega*)`` target pair (``v_targets`` x
   ``w_targets``): each step takes the discrete action that moves ``(v, omega)`` toward the target
   (the env's own ``action_dv`` / ``action_dw`` increments), plus the previous best sequence shifted
   by the steps executed since (plan continuity). ``C`` candidates, ``H = horizon`` steps.
2. **Robot rollout**: the env's unicycle update for every candidate at once: ``[C, H, 2]`` positions.
3. **Crowd rollout**: ORCA (pyrvo, the simulator's own model and mu mapping,
   :func:`prism_rl.sim.crowd.orca_parameters`) from the current human positions and velocities,
   toward their current goals, for ``H`` steps. With ``prediction="per_candidate"`` each candidate
   gets its own crowd that reacts to that candidate's robot motion: one RVO2 simulator per episode
   holds ``C`` copies of the arena, ``tile_spacing`` apart, so one ``do_step`` advances all of them.
   Humans blind to the robot (``Scenario.human_sees_robot``) move in a robot-free copy, exactly as
   the simulator does (:class:`prism_rl.sim.crowd.Crowd`). ``prediction="shared"`` uses one copy in
   which the robot follows the previous best plan (cheaper, ``C`` times fewer ORCA steps).
4. **Score**: the env's own reward terms (:func:`prism_rl.sim.dynamics.step_reward`, which
   :meth:`prism_rl.sim.world.World.step` uses, same order: collision,
   goal, danger, else progress; minus the spin, reverse and time penalties), summed over the horizon
   with ``discount`` and cut at the first collision or goal. Progress is measured on a geodesic
   distance field to the goal (Dijkstra on a ``grid_resolution`` grid around the furniture), the
   navigation-function form of the env's Euclidean potential, so furniture does not trap the robot.
   The best candidate's actions are executed until the next replan.

The planner reads the simulator's state (positions, velocities, goals, who sees the robot, boxes):
every crowd model has the same privileged knowledge except mu. With ``visibility="unknown"`` it is
not told who sees the robot and predicts every human with the prior's more likely label
(:func:`predicted_blind`), so ``true`` - ``nominal`` is the value of mu without that knowledge. Plain numpy + pyrvo, no torch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyrvo

from prism_rl.sim.config import SimConfig
from prism_rl.sim.crowd import _box_polygon, orca_parameters
from prism_rl.sim.dynamics import potential_reward, step_reward, unicycle_move, unicycle_speeds
from prism_rl.sim.geometry import point_box_distance
from prism_rl.sim.scenario import wall_boxes

#: crowd models the planner can use, in report order
CROWD_MODELS = ("true", "nominal", "constant_velocity", "estimated")
PREDICTIONS = ("per_candidate", "shared")
#: what the planner is told of who sees the robot (``planner.visibility``)
VISIBILITIES = ("known", "unknown")


@dataclass
class PlannerConfig:
    """Settings of the model-predictive controller (mirrored by ``planner:`` in ``conf/headroom.yaml``)."""

    #: prediction horizon in env steps (dt each): 20 = 2 s
    horizon: int = 20
    #: plan every this many env steps; the best sequence's actions run in between
    replan_every: int = 2
    #: target linear speeds (m/s) and turn rates (rad/s) of the candidate sequences
    v_targets: tuple[float, ...] = (0.0, 0.25, 0.5)
    w_targets: tuple[float, ...] = (-1.0, -0.4, 0.0, 0.4, 1.0)
    #: ``per_candidate`` (each candidate's own reactive crowd) or ``shared`` (one crowd, previous plan)
    prediction: str = "shared"
    #: per-step discount of the horizon's rewards (later predictions are less certain)
    discount: float = 0.95
    #: mu every human gets under the ``nominal`` model (and ``estimated`` before a first estimate)
    nominal_mu: float = 0.5
    #: extra surface margin (m) under which a predicted robot-human contact counts as a collision
    collision_margin: float = 0.12
    #: geodesic distance field: cell size (m) and cost factor of cells closer than the robot radius
    #: + ``field_clearance`` to furniture or walls
    grid_resolution: float = 0.1
    field_clearance: float = 0.1
    field_penalty: float = 4.0
    #: cost factor of cells the robot cannot occupy (closer than its radius): finite, so the field is
    #: defined everywhere, but no detour is ever that long
    field_blocked: float = 1000.0
    #: distance between the arena copies inside the planner's RVO2 simulator (> arena + neighbour range)
    tile_spacing: float = 30.0
    #: ``known``: the planner is told who sees the robot (``Scenario.human_sees_robot``); ``unknown``: it
    #: predicts every human with the more likely label under the env's ``robot_visible_fraction``
    #: (all blind below 0.5, all seeing from 0.5), see :func:`predicted_blind`
    visibility: str = "known"

    def validate(self, prefix: str = "planner.") -> "PlannerConfig":
        """Check every field (:class:`~prism_rl.validation.Checker`); one error names each bad field."""
        from prism_rl.validation import Checker

        c = Checker(self, prefix).types()
        c.at_least("horizon", 1)
        c.at_least("replan_every", 1)
        if c.ok("horizon", "replan_every"):
            c.require(self.replan_every <= self.horizon, "replan_every", f"must be <= {prefix}horizon={self.horizon}")
        for name in ("v_targets", "w_targets"):
            c.require(len(getattr(self, name)) >= 1, name, "must be a non-empty list of finite numbers")
        c.one_of("prediction", PREDICTIONS)
        c.in_range("discount", 0.0, 1.0, lo_open=True)
        c.in_range("nominal_mu", 0.0, 1.0)
        c.nonnegative("collision_margin", "field_clearance")
        c.in_range("grid_resolution", 0.01, 1.0)
        c.at_least("field_penalty", 1.0)
        c.require(self.field_blocked >= self.field_penalty, "field_blocked",
                  f"must be >= {prefix}field_penalty={self.field_penalty:g}")
        c.positive("tile_spacing")
        c.one_of("visibility", VISIBILITIES)
        c.done()
        return self


def predicted_blind(cfg: SimConfig, pcfg: PlannerConfig, blind: np.ndarray, num_humans: int) -> np.ndarray:
    """The humans the planner's crowd model moves as blind to the robot.

    ``visibility="known"``: the true ``blind`` indices. ``unknown``: one label for everyone, the more
    likely one under the prior ``cfg.robot_visible_fraction`` (the maximum a-posteriori guess without
    an observation): every human blind when the fraction is below 0.5, none otherwise. Blind is
    also the cautious guess where it is chosen: a planner that expects no one to make way keeps its
    distance from everyone.
    """
    if pcfg.visibility == "known":
        return np.asarray(blind, dtype=np.int64)
    if cfg.robot_visible_fraction < 0.5:
        return np.arange(num_humans, dtype=np.int64)
    return np.zeros(0, dtype=np.int64)


# ================================================================================ robot rollout
def tracking_actions(cfg: SimConfig, v0: float, w0: float, targets: np.ndarray, horizon: int) -> np.ndarray:
    """``[C, H]`` discrete actions steering ``(v, omega)`` from ``(v0, w0)`` toward each target.

    Args:
        targets: ``[C, 2]`` target ``(v*, omega*)`` pairs.
    """
    dv, dw = np.asarray(cfg.action_dv), np.asarray(cfg.action_dw)
    c = len(targets)
    v, w = np.full(c, float(v0)), np.full(c, float(w0))
    out = np.zeros((c, horizon), dtype=np.int64)
    for t in range(horizon):
        iv = np.abs(v[:, None] + dv[None] - targets[:, :1]).argmin(axis=1)  # closest reachable speed
        iw = np.abs(w[:, None] + dw[None] - targets[:, 1:]).argmin(axis=1)
        out[:, t] = iv * 3 + iw
        v = np.clip(v + dv[iv], -cfg.v_max, cfg.v_max)
        w = np.clip(w + dw[iw], -cfg.w_max, cfg.w_max)
    return out


def robot_rollout(cfg: SimConfig, position, heading: float, v0: float, w0: float, actions: np.ndarray):
    """The env's unicycle update (:func:`prism_rl.sim.dynamics.unicycle_speeds` and
    :func:`~prism_rl.sim.dynamics.unicycle_move`, what :meth:`World.step` runs) for ``[C, H]`` discrete
    action sequences.

    Returns:
        ``start [C, H, 2]`` (position at the start of each step: where the humans see the robot),
        ``velocity [C, H, 2]`` (world-frame velocity during each step), ``end [C, H, 2]`` (after it),
        ``v [C, H]`` and ``w [C, H]`` (the speeds during each step), ``theta [C, H]`` (heading during it).
    """
    c, horizon = actions.shape
    v, w, theta = np.empty((c, horizon)), np.empty((c, horizon)), np.empty((c, horizon))
    velocity, end = np.empty((c, horizon, 2)), np.empty((c, horizon, 2))
    vv, ww = np.full(c, float(v0)), np.full(c, float(w0))
    pos = np.broadcast_to(np.asarray(position, dtype=float), (c, 2))
    head = np.full(c, float(heading))
    for t in range(horizon):  # the env's own step (prism_rl.sim.dynamics), step by step
        vv, ww = unicycle_speeds(cfg, vv, ww, actions[:, t], discrete=True)
        theta[:, t], velocity[:, t], pos, head = unicycle_move(cfg, pos, head, vv, ww)
        v[:, t], w[:, t], end[:, t] = vv, ww, pos
    start = np.concatenate([np.broadcast_to(np.asarray(position, float), (c, 1, 2)), end[:, :-1]], axis=1)
    return start, velocity, end, v, w, theta


def static_boxes(cfg: SimConfig, boxes: np.ndarray) -> np.ndarray:
    """``[B + 4, 4]``: an episode's furniture ``[B, 4]`` and the arena walls."""
    return np.concatenate([np.asarray(boxes, float).reshape(-1, 4), wall_boxes(cfg)])


# =============================================================================== distance field
class DistanceField:
    """Geodesic distance (m) to ``goal`` around ``boxes`` on a grid over the arena, bilinearly read.

    Cells closer than ``robot_radius + clearance`` to a box or wall cost ``penalty`` times more to
    cross and cells closer than ``robot_radius`` (where the robot cannot be) ``blocked`` times more,
    so the field is finite everywhere, never cuts through furniture and leads away from it.
    """

    def __init__(self, cfg: SimConfig, boxes: np.ndarray, goal, resolution: float, clearance: float,
                 penalty: float, blocked: float = 1000.0):
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra

        half = cfg.arena_size / 2
        n = int(np.ceil(cfg.arena_size / resolution)) + 1
        self.origin, self.res, self.n = -half, cfg.arena_size / (n - 1), n
        xs = self.origin + np.arange(n) * self.res
        gx, gy = np.meshgrid(xs, xs, indexing="ij")
        cells = np.stack([gx.ravel(), gy.ravel()], axis=1)
        clear = point_box_distance(cells, static_boxes(cfg, boxes)).min(axis=1)
        cost = np.where(clear < cfg.robot_radius, blocked,
                        np.where(clear < cfg.robot_radius + clearance, penalty, 1.0))
        rows, cols, weights = [], [], []
        for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
            ii, jj = np.meshgrid(np.arange(n - di), np.arange(max(0, -dj), n - max(0, dj)), indexing="ij")
            a = (ii * n + jj).ravel()
            b = ((ii + di) * n + jj + dj).ravel()
            wgt = self.res * np.hypot(di, dj) * 0.5 * (cost[a] + cost[b])
            rows += [a, b]
            cols += [b, a]
            weights += [wgt, wgt]
        graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                           shape=(n * n, n * n)).tocsr()
        g = np.clip(np.round((np.asarray(goal, float) - self.origin) / self.res).astype(int), 0, n - 1)
        dist = dijkstra(graph, indices=int(g[0] * n + g[1]))
        self.values = dist.reshape(n, n)
        self.goal = np.asarray(goal, float)
        self._goal_cell = xs[g]

    def direction(self, points: np.ndarray) -> np.ndarray:
        """``[..., 2]`` unit direction of steepest descent at ``points`` ``[..., 2]`` (central differences)."""
        p = np.asarray(points, float)
        e = 0.5 * self.res
        grad = np.stack([self(p + [e, 0.0]) - self(p - [e, 0.0]), self(p + [0.0, e]) - self(p - [0.0, e])], axis=-1)
        norm = np.linalg.norm(grad, axis=-1, keepdims=True)
        to_goal = self.goal - p
        fallback = to_goal / np.maximum(np.linalg.norm(to_goal, axis=-1, keepdims=True), 1e-9)
        return np.where(norm > 1e-9, -grad / np.maximum(norm, 1e-9), fallback)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Geodesic distance at ``points`` ``[..., 2]`` -> ``[...]`` (bilinear; Euclidean near the goal)."""
        p = np.asarray(points, float)
        u = np.clip((p - self.origin) / self.res, 0.0, self.n - 1 - 1e-9)
        i0 = np.floor(u).astype(int)
        f = u - i0
        i, j = i0[..., 0], i0[..., 1]
        v = self.values
        d = ((1 - f[..., 0]) * (1 - f[..., 1]) * v[i, j] + f[..., 0] * (1 - f[..., 1]) * v[i + 1, j]
             + (1 - f[..., 0]) * f[..., 1] * v[i, j + 1] + f[..., 0] * f[..., 1] * v[i + 1, j + 1])
        euclid = np.linalg.norm(p - self.goal, axis=-1)
        near = np.linalg.norm(p - self._goal_cell, axis=-1) < 2 * self.res
        return np.where(near, euclid, np.maximum(d, euclid))


# ================================================================================ crowd rollout
class CrowdPredictor:
    """ORCA predictions of one env's humans for one episode (pyrvo; the simulator's own model).

    Holds an RVO2 simulator with ``tiles`` copies of the arena (each: the humans, the robot as a
    reciprocal agent, the furniture and walls), and, when some humans are blind to the robot, a
    robot-free copy for them, as :class:`prism_rl.sim.crowd.Crowd` does.
    """

    def __init__(self, cfg: SimConfig, boxes: np.ndarray, num_humans: int, blind: np.ndarray, tiles: int,
                 spacing: float):
        self.cfg, self.h, self.tiles = cfg, int(num_humans), int(tiles)
        self.blind = np.asarray(blind, dtype=np.int64)
        self.seeing = np.setdiff1d(np.arange(self.h), self.blind)
        self.offsets = np.stack([np.arange(self.tiles) * spacing, np.zeros(self.tiles)], axis=1)
        statics = static_boxes(cfg, boxes)
        self.mu = np.full(self.h, np.nan)
        self.sim = self._make(statics, self.tiles, with_robot=True)
        self.blind_sim = self._make(statics, 1, with_robot=False) if len(self.blind) else None

    def _make(self, statics, tiles: int, with_robot: bool):
        cfg = self.cfg
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(cfg.dt)
        params = orca_parameters(cfg, np.full(self.h, 0.5))
        for c in range(tiles):
            ox, oy = self.offsets[c]
            for j in range(self.h):
                sim.add_agent((ox, oy), float(params["neighbor_dist"][j]), cfg.human_max_neighbors,
                              float(params["time_horizon"][j]), float(params["time_horizon_obst"][j]),
                              float(params["radius"][j]), cfg.human_max_speed)
            if with_robot:
                sim.add_agent((ox, oy), 0.0, 0, 1.0, 1.0, cfg.robot_radius, cfg.v_max)
            for box in statics:
                sim.add_obstacle(_box_polygon(box + np.array([ox, oy, 0.0, 0.0])))
        sim.process_obstacles()
        return sim

    def set_stiffness(self, mu: np.ndarray) -> None:
        """Give the humans ORCA parameters for ``mu`` ``[h]`` (only those that changed are written)."""
        mu = np.asarray(mu, dtype=float)
        changed = np.flatnonzero(~np.isclose(mu, self.mu))
        if len(changed) == 0:
            return
        params = orca_parameters(self.cfg, mu)
        stride = self.h + 1
        for sim, tiles, step in ((self.sim, self.tiles, stride), (self.blind_sim, 1, self.h)):
            if sim is None:
                continue
            for c in range(tiles):
                for j in changed:
                    a = c * step + int(j)
                    sim.set_agent_neighbor_dist(a, float(params["neighbor_dist"][j]))
                    sim.set_agent_time_horizon(a, float(params["time_horizon"][j]))
                    sim.set_agent_time_horizon_obst(a, float(params["time_horizon_obst"][j]))
                    sim.set_agent_radius(a, float(params["radius"][j]))
        self.mu = mu.copy()

    def predict(self, position, velocity, goal, robot_start, robot_velocity) -> np.ndarray:
        """Human positions after each of ``H`` steps, per tile: ``[tiles, H, h, 2]``.

        Args:
            position, velocity, goal: ``[h, 2]`` the humans' current state and goals (arena frame).
            robot_start: ``[tiles, H, 2]`` robot position at the start of each step.
            robot_velocity: ``[tiles, H, 2]`` robot velocity during each step.
        """
        cfg, h, tiles = self.cfg, self.h, self.tiles
        horizon = robot_start.shape[1]
        out = np.zeros((tiles, horizon, h, 2))
        if h == 0:
            return out
        stride = h + 1
        pos = np.repeat(np.asarray(position, float)[None], tiles, axis=0)  # [tiles, h, 2], local frame
        goal = np.asarray(goal, float)
        sim, bsim = self.sim, self.blind_sim
        for c in range(tiles):
            ox, oy = self.offsets[c]
            for j in range(h):
                sim.set_agent_position(c * stride + j, (position[j, 0] + ox, position[j, 1] + oy))
                sim.set_agent_velocity(c * stride + j, (velocity[j, 0], velocity[j, 1]))
        if bsim is not None:
            for j in range(h):
                bsim.set_agent_position(j, (position[j, 0], position[j, 1]))
                bsim.set_agent_velocity(j, (velocity[j, 0], velocity[j, 1]))
        for t in range(horizon):
            to_goal = goal[None] - pos
            dist = np.linalg.norm(to_goal, axis=-1, keepdims=True)
            speed = np.minimum(cfg.human_max_speed, dist / cfg.dt)
            pref = np.where(dist > 1e-9, to_goal / np.maximum(dist, 1e-9) * speed, 0.0).tolist()
            rs, rv = robot_start[:, t].tolist(), robot_velocity[:, t].tolist()
            for c in range(tiles):
                ox, oy = self.offsets[c]
                r = c * stride + h
                sim.set_agent_position(r, (rs[c][0] + ox, rs[c][1] + oy))
                sim.set_agent_velocity(r, tuple(rv[c]))
                sim.set_agent_pref_velocity(r, tuple(rv[c]))
                pc = pref[c]
                for j in range(h):
                    sim.set_agent_pref_velocity(c * stride + j, tuple(pc[j]))
            sim.do_step()
            if bsim is not None:
                p0 = pref[0]
                for j in range(h):
                    bsim.set_agent_pref_velocity(j, tuple(p0[j]))
                bsim.do_step()
            for c in range(tiles):
                ox, oy = self.offsets[c]
                for j in range(h):
                    p = sim.get_agent_position(c * stride + j)
                    pos[c, j, 0], pos[c, j, 1] = p.x - ox, p.y - oy
            if bsim is not None:
                # blind humans move as if the robot were absent; seeing humans are synced back (Crowd)
                for j in self.blind:
                    j = int(j)
                    p, v = bsim.get_agent_position(j), bsim.get_agent_velocity(j)
                    for c in range(tiles):
                        ox, oy = self.offsets[c]
                        sim.set_agent_position(c * stride + j, (p.x + ox, p.y + oy))
                        sim.set_agent_velocity(c * stride + j, (v.x, v.y))
                        pos[c, j] = (p.x, p.y)
                for j in self.seeing:
                    j = int(j)
                    v = sim.get_agent_velocity(j)
                    bsim.set_agent_position(j, (pos[0, j, 0], pos[0, j, 1]))
                    bsim.set_agent_velocity(j, (v.x, v.y))
            out[:, t] = pos
        return out


def constant_velocity(position, velocity, horizon: int, dt: float) -> np.ndarray:
    """``[1, H, h, 2]``: humans keep their current velocity (no interaction model)."""
    steps = np.arange(1, horizon + 1)[:, None, None] * dt
    return (np.asarray(position, float)[None] + np.asarray(velocity, float)[None] * steps)[None]


# ======================================================================================= scoring
def heading_cost(cfg: SimConfig, field: DistanceField, position: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Distance-equivalent (m) of turning from ``heading`` to the field's descent direction at ``position``:
    ``|angle| * v_max / w_max`` (the ground the robot could have covered while turning in place)."""
    d = field.direction(position)
    diff = np.arctan2(d[..., 1], d[..., 0]) - heading
    return np.abs((diff + np.pi) % (2 * np.pi) - np.pi) * cfg.v_max / cfg.w_max


def score(cfg: SimConfig, pcfg: PlannerConfig, field: DistanceField, statics: np.ndarray, goal,
          position, heading: float, end: np.ndarray, theta: np.ndarray, v: np.ndarray, w: np.ndarray,
          humans: np.ndarray) -> np.ndarray:
    """Discounted sum of the env's reward terms for each candidate, ``[C]``.

    The progress term of the last step also counts the heading: the cost-to-go after the horizon
    is the geodesic distance plus :func:`heading_cost`, so turning toward the route is progress.

    Args:
        statics: ``[B + 4, 4]`` furniture and walls (:func:`static_boxes`).
        end: ``[C, H, 2]`` robot positions after each step; ``theta``, ``v``, ``w``: ``[C, H]``.
        humans: ``[C or 1, H, h, 2]`` predicted human positions after each step.
    """
    c, horizon = v.shape
    d_obst = point_box_distance(end.reshape(-1, 2), statics).min(axis=1).reshape(c, horizon)
    collision_obstacle = d_obst < cfg.robot_radius
    radii = cfg.human_radius + cfg.robot_radius
    if humans.shape[2]:
        d_each = np.linalg.norm(end[:, :, None] - humans, axis=-1) - radii  # [C, H, h] surface distances
        d_h = d_each.min(axis=-1)
        # a predicted contact is a surface distance under the margin; a human already inside the margin
        # counts only if it comes closer than it is now (else a robot next to a human could never move)
        now = np.linalg.norm(humans[:, 0] - np.asarray(position, float), axis=-1) - radii  # [C or 1, h], after one step
        threshold = np.minimum(pcfg.collision_margin, np.maximum(now - 0.01, 0.0))[:, None]
        collision_human = (d_each < threshold).any(axis=-1)
    else:
        d_h = np.full((c, horizon), np.inf)
        collision_human = np.zeros((c, horizon), bool)
    collision = collision_obstacle | collision_human
    success = (np.linalg.norm(end - np.asarray(goal, float), axis=-1) < cfg.goal_tolerance) & ~collision
    geo = field(np.concatenate([np.broadcast_to(np.asarray(position, float), (c, 1, 2)), end], axis=1))
    progress = potential_reward(cfg, geo[:, :-1], geo[:, 1:])
    turn = heading_cost(cfg, field, np.asarray(position, float), float(heading)) - heading_cost(
        cfg, field, end[:, -1], theta[:, -1])
    progress[:, -1] += cfg.potential_factor * turn
    # the env's reward terms (prism_rl.sim.dynamics.step_reward), without a time limit inside the horizon
    reward = step_reward(cfg, progress=progress, d_min=d_h, v=v, w=w, collision=collision, success=success)
    ended = collision | success
    alive = np.concatenate([np.ones((c, 1), bool), ~np.cumsum(ended, axis=1)[:, :-1].astype(bool)], axis=1)
    return (reward * alive * pcfg.discount ** np.arange(horizon)).sum(axis=1)


# ====================================================================================== planner
class EnvPlan:
    """One env's episode: the distance field, the ORCA predictor and the current plan."""

    def __init__(self, cfg: SimConfig, pcfg: PlannerConfig, boxes, goal, num_humans: int, blind, targets):
        self.field = DistanceField(cfg, boxes, goal, pcfg.grid_resolution, pcfg.field_clearance, pcfg.field_penalty,
                                   pcfg.field_blocked)
        tiles = len(targets) + 1 if pcfg.prediction == "per_candidate" else 1
        self.predictor = CrowdPredictor(cfg, boxes, num_humans, blind, tiles, pcfg.tile_spacing)
        self.statics, self.goal = static_boxes(cfg, boxes), np.asarray(goal, float)
        self.plan: np.ndarray | None = None  # [H] actions of the best candidate
        self.cursor = 0  # actions of ``plan`` already executed


class MPCPlanner:
    """Plans actions for every env of a :class:`~prism_rl.sim.world.World` under one crowd model.

    Call :meth:`act` once per env step with the world and the humans' mu ``[N, K]`` under the model
    (``None`` for ``constant_velocity``); it returns ``[N]`` discrete actions.
    """

    def __init__(self, cfg: SimConfig, pcfg: PlannerConfig):
        if cfg.action_space != "discrete":
            raise ValueError(f"the headroom planner needs action_space='discrete', got {cfg.action_space!r}")
        self.cfg, self.pcfg = cfg, pcfg.validate()
        vt, wt = np.meshgrid(pcfg.v_targets, pcfg.w_targets, indexing="ij")
        self.targets = np.stack([vt.ravel(), wt.ravel()], axis=1)  # [C - 1, 2]
        self.plans: dict[int, EnvPlan] = {}
        self.episodes: dict[int, int] = {}

    def act(self, world, mu: np.ndarray | None) -> np.ndarray:
        n = world.num_envs
        actions = np.zeros(n, dtype=np.int64)
        for i in range(n):
            if self.episodes.get(i) != int(world.episode_index[i]):
                self._start(world, i)
            plan = self.plans[i]
            if plan.plan is None or plan.cursor >= self.pcfg.replan_every:
                self._replan(world, i, None if mu is None else mu[i])
            actions[i] = plan.plan[plan.cursor]
            plan.cursor += 1
        return actions

    def _start(self, world, i: int) -> None:
        crowd, h = world.crowd, int(world.crowd.num_humans[i])
        boxes = world.boxes[i, world.num_walls: world.num_static[i]].copy()
        blind = predicted_blind(self.cfg, self.pcfg, crowd.blind[i], h)
        self.plans[i] = EnvPlan(self.cfg, self.pcfg, boxes, world.robot_goal[i].copy(), h, blind, self.targets)
        self.episodes[i] = int(world.episode_index[i])

    def _replan(self, world, i: int, mu: np.ndarray | None) -> None:
        cfg, pcfg, plan = self.cfg, self.pcfg, self.plans[i]
        crowd, h = world.crowd, int(world.crowd.num_humans[i])
        v0, w0 = float(world.robot_v[i]), float(world.robot_w[i])
        cands = tracking_actions(cfg, v0, w0, self.targets, pcfg.horizon)
        if plan.plan is not None:  # the previous best plan, shifted, its last action repeated
            rest = plan.plan[plan.cursor:]
            prev = np.concatenate([rest, np.full(pcfg.horizon - len(rest), rest[-1] if len(rest) else 4)])
        else:
            prev = cands[len(cands) // 2]
        cands = np.concatenate([cands, prev[None]])
        start, vel, end, v, w, theta = robot_rollout(cfg, world.robot_position[i], world.robot_heading[i], v0, w0, cands)
        pos, hvel, goal = crowd.position[i, :h], crowd.velocity[i, :h], crowd.goal[i, :h]
        if mu is None:
            humans = constant_velocity(pos, hvel, pcfg.horizon, cfg.dt)
        else:
            plan.predictor.set_stiffness(mu[:h])
            if pcfg.prediction == "per_candidate":
                humans = plan.predictor.predict(pos, hvel, goal, start, vel)
            else:
                humans = plan.predictor.predict(pos, hvel, goal, start[-1:], vel[-1:])
        scores = score(cfg, pcfg, plan.field, plan.statics, plan.goal, world.robot_position[i], world.robot_heading[i],
                       end, theta, v, w, humans)
        plan.plan = cands[int(np.argmax(scores))]
        plan.cursor = 0


__all__ = ["CROWD_MODELS", "PREDICTIONS", "PlannerConfig", "MPCPlanner", "CrowdPredictor", "DistanceField",
           "tracking_actions", "robot_rollout", "constant_velocity", "score"]
