"""The batched crowd-navigation world: PyBullet scene of record, ORCA crowds, robots, LiDAR.

``World`` simulates ``num_envs`` independent 9 m arenas tiled in one PyBullet (DIRECT) client, far
enough apart (``tile_spacing``) that they never see each other. PyBullet holds the walls, furniture
boxes, human cylinders and robot bodies; robot collisions are PyBullet contacts (penetration
depth < 0) after every body is moved to its new pose. Human motion comes from ORCA
(:mod:`prism_rl.sim.crowd`); LiDAR and human line of sight are cast analytically over the same
boxes (:mod:`prism_rl.sim.geometry`, checked against ``rayTestBatch``).

Plain numpy in and out, no torch. Arrays are batch-first: ``[N, ...]``.
"""

from __future__ import annotations

import numpy as np
import pybullet as p

from prism_rl.sim.config import SimConfig
from prism_rl.sim.crowd import Crowd
from prism_rl.sim.dynamics import potential_reward, step_reward, unicycle_move, unicycle_speeds
from prism_rl.sim.geometry import cast_rays, line_of_sight
from prism_rl.sim.scenario import Scenario, wall_boxes

#: collision filter groups: the robot collides with humans and statics, nothing else collides
_ROBOT, _HUMAN, _STATIC = 1, 2, 4
_PARK_Z = -50.0  # absent humans wait below the floor of their own tile
_BOX_COLOUR = [0.55, 0.4, 0.25, 1]
#: human bodies within robot_radius + human_radius + this of a robot are kept at their true pose (m)
_SYNC_MARGIN = 0.1

OUTCOMES = ("success", "collision_human", "collision_obstacle", "timeout")


def stiffness_colour(mu: float) -> list[float]:
    """RGBA from blue (mu = 0, aggressive) to red (mu = 1, cautious)."""
    mu = float(np.clip(mu, 0.0, 1.0))
    return [mu, 0.15, 1.0 - mu, 1.0]


class World:
    """``num_envs`` arenas stepped together.

    Robot state ``[N]`` / ``[N, 2]``: ``robot_position``, ``robot_heading``, ``robot_v``,
    ``robot_w`` (unicycle), ``robot_goal``. Humans live in ``self.crowd``.
    """

    def __init__(self, cfg: SimConfig, num_envs: int):
        if int(num_envs) < 1:
            raise ValueError(f"num_envs={num_envs} must be >= 1")
        self.cfg = cfg
        self.num_envs = n = int(num_envs)
        k = cfg.max_humans
        self.client = p.connect(p.DIRECT)
        cols = int(np.ceil(np.sqrt(n)))
        self.offsets = np.stack([np.arange(n) % cols, np.arange(n) // cols], axis=1) * cfg.tile_spacing
        self.crowd = Crowd(cfg, n)
        self.ray_angles = np.arange(cfg.lidar_rays) * (2 * np.pi / cfg.lidar_rays)

        # robot and episode state
        self.robot_position = np.zeros((n, 2))
        self.robot_heading = np.zeros(n)
        self.robot_v = np.zeros(n)
        self.robot_w = np.zeros(n)
        self.robot_goal = np.zeros((n, 2))
        self.step_count = np.zeros(n, dtype=np.int64)
        self.episode_index = np.zeros(n, dtype=np.int64)  # episodes started per env (agent ids derive from it)
        self.prev_agents_position = np.zeros((n, k + 1, 2))
        self.path_length = np.zeros(n)
        self.min_human_distance = np.full(n, np.inf)
        self.intrusion_steps = np.zeros(n, dtype=np.int64)
        self.outcome = {name: np.zeros(n, dtype=bool) for name in OUTCOMES}
        self.goal_distance = np.zeros(n)

        # static geometry for the analytic caster: furniture then walls, padded to a fixed size
        walls = wall_boxes(cfg)
        self.num_walls = len(walls)
        self.boxes = np.zeros((n, cfg.max_boxes + len(walls), 4))
        self.boxes[:, : len(walls)] = walls
        self.num_static = np.full(n, len(walls), dtype=np.int64)

        self._build_bodies(walls)

    # --------------------------------------------------------------- pybullet
    def _shape(self, kind, **kw):
        return p.createCollisionShape(kind, physicsClientId=self.client, **kw)

    def _body(self, shape, position, mass=0.0, group=_STATIC, mask=_ROBOT, colour=None):
        body = p.createMultiBody(mass, shape, -1, list(position), physicsClientId=self.client)
        p.setCollisionFilterGroupMask(body, -1, group, mask, physicsClientId=self.client)
        if colour is not None:
            p.changeVisualShape(body, -1, rgbaColor=colour, physicsClientId=self.client)
        return body

    def _build_bodies(self, walls):
        cfg, n, k = self.cfg, self.num_envs, self.cfg.max_humans
        human_shape = self._shape(p.GEOM_CYLINDER, radius=cfg.human_radius, height=cfg.human_height)
        # the robot is a (never simulated) dynamic body: Bullet reports no static-static contacts
        robot_shape = self._shape(p.GEOM_CYLINDER, radius=cfg.robot_radius, height=cfg.robot_height)
        goal_visual = p.createVisualShape(p.GEOM_CYLINDER, radius=cfg.goal_tolerance, length=0.01,
                                          rgbaColor=[0.1, 0.8, 0.1, 1.0], physicsClientId=self.client)
        self.body_kind: dict[int, str] = {}
        self._box_shapes: dict[tuple[float, float], int] = {}  # PyBullet cannot free shapes: reuse them
        self.robot_bodies, self.human_bodies, self.box_bodies, self.goal_bodies = [], [], [], []
        #: [N, K, 2] where each human body stands in PyBullet (arena frame; inf: parked below the floor)
        self._human_body_xy = np.full((n, k, 2), np.inf)
        for i in range(n):
            ox, oy = self.offsets[i]
            for wall in walls:
                shape = self._shape(p.GEOM_BOX, halfExtents=[wall[2], wall[3], cfg.wall_height / 2])
                body = self._body(shape, (ox + wall[0], oy + wall[1], cfg.wall_height / 2), colour=[0.3, 0.3, 0.3, 1])
                self.body_kind[body] = "collision_obstacle"
            robot = self._body(robot_shape, (ox, oy, cfg.robot_height / 2), mass=1.0, group=_ROBOT,
                               mask=_HUMAN | _STATIC, colour=[1.0, 0.8, 0.0, 1.0])
            self.robot_bodies.append(robot)
            humans = []
            for _ in range(k):
                body = self._body(human_shape, (ox, oy, _PARK_Z), group=_HUMAN)
                self.body_kind[body] = "collision_human"
                humans.append(body)
            self.human_bodies.append(humans)
            self.box_bodies.append([])
            self.goal_bodies.append(
                p.createMultiBody(0, -1, goal_visual, [ox, oy, 0.005], physicsClientId=self.client)
            )

    def _set_boxes(self, i: int, boxes: np.ndarray) -> None:
        """Env ``i``'s furniture as one fixed PyBullet body with a link per box.

        One ``createMultiBody`` call per reset instead of one per box: body creation is the costly
        PyBullet call on resets (a pool of per-box bodies does not help, box shapes are size-specific).
        Each link is a collision object of its own, placed at the box's pose (the base sits at the
        tile origin), so contacts, ray tests and renders see exactly the boxes of before.
        """
        cfg, cl = self.cfg, self.client
        for body in self.box_bodies[i]:
            del self.body_kind[body]
            p.removeBody(body, physicsClientId=cl)
        self.box_bodies[i] = []
        if len(boxes) == 0:
            return
        ox, oy = self.offsets[i]
        shapes = []
        for _, _, hw, hh in boxes:
            size = (round(float(hw), 6), round(float(hh), 6))
            if size not in self._box_shapes:
                self._box_shapes[size] = self._shape(p.GEOM_BOX, halfExtents=[hw, hh, cfg.box_height / 2])
            shapes.append(self._box_shapes[size])
        m = len(boxes)
        z = cfg.box_height / 2
        body = p.createMultiBody(
            0.0, -1, -1, [float(ox), float(oy), 0.0],
            linkMasses=[0.0] * m, linkCollisionShapeIndices=shapes, linkVisualShapeIndices=[-1] * m,
            linkPositions=[[float(cx), float(cy), z] for cx, cy, _, _ in boxes],
            linkOrientations=[[0.0, 0.0, 0.0, 1.0]] * m, linkInertialFramePositions=[[0.0, 0.0, 0.0]] * m,
            linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]] * m, linkParentIndices=[0] * m,
            linkJointTypes=[p.JOINT_FIXED] * m, linkJointAxis=[[0.0, 0.0, 1.0]] * m, physicsClientId=cl,
        )
        for link in range(m):
            p.setCollisionFilterGroupMask(body, link, _STATIC, _ROBOT, physicsClientId=cl)
            p.changeVisualShape(body, link, rgbaColor=_BOX_COLOUR, physicsClientId=cl)
        self.body_kind[body] = "collision_obstacle"
        self.box_bodies[i].append(body)

    def _sync_bodies(self, envs, everything: bool = False) -> None:
        """Move the robot bodies of ``envs`` to their current poses, and the human bodies that can
        touch them (all human bodies with ``everything``, e.g. before a render).

        PyBullet is read only for robot contacts (penetration < 0) and renders. A human body is moved
        when it or the human is within ``robot_radius + human_radius + _SYNC_MARGIN`` of the robot:
        bodies left behind are farther than that from the robot, as are the humans they stand for,
        so robot contacts are exactly those of a fully synchronised scene at a fraction of the
        ``resetBasePositionAndOrientation`` calls (most humans are far from the robot).
        """
        cfg, cl = self.cfg, self.client
        envs = np.asarray(list(envs), dtype=np.int64)
        if len(envs) == 0:
            return
        reset_pose = p.resetBasePositionAndOrientation
        hz, rz = cfg.human_height / 2, cfg.robot_height / 2
        for i in envs.tolist():
            ox, oy = self.offsets[i]
            x, y = self.robot_position[i]
            quat = p.getQuaternionFromEuler((0.0, 0.0, float(self.robot_heading[i])))
            reset_pose(self.robot_bodies[i], (ox + x, oy + y, rz), quat, physicsClientId=cl)
        pos, placed = self.crowd.position[envs], self._human_body_xy[envs]
        move = self.crowd.present[envs] & (pos != placed).any(-1)
        if not everything:
            reach = cfg.robot_radius + cfg.human_radius + _SYNC_MARGIN
            robot = self.robot_position[envs, None]
            with np.errstate(invalid="ignore"):  # inf - inf for parked bodies: not near
                near = (np.linalg.norm(pos - robot, axis=-1) < reach) | (np.linalg.norm(placed - robot, axis=-1) < reach)
            move &= near
        for a, j in zip(*np.nonzero(move)):
            i = int(envs[a])
            ox, oy = self.offsets[i]
            px, py = pos[a, j]
            reset_pose(self.human_bodies[i][j], (ox + px, oy + py, hz), (0, 0, 0, 1), physicsClientId=cl)
            self._human_body_xy[i, j] = (px, py)

    def robot_contacts(self, envs) -> dict[str, np.ndarray]:
        """PyBullet contacts of each robot: ``{"collision_human": [N] bool, "collision_obstacle": [N] bool}``."""
        p.performCollisionDetection(physicsClientId=self.client)
        out = {"collision_human": np.zeros(self.num_envs, bool), "collision_obstacle": np.zeros(self.num_envs, bool)}
        for i in envs:
            for contact in p.getContactPoints(bodyA=self.robot_bodies[i], physicsClientId=self.client):
                if contact[8] < 0.0:
                    kind = self.body_kind.get(contact[2])
                    if kind is not None:
                        out[kind][i] = True
        return out

    # ------------------------------------------------------------------ reset
    def restart_episode_count(self) -> None:
        """Count episodes from zero again, so the next episodes get the agent ids the first ones got.

        Agent ids (``observe()["agents_id"]``) are unique per (env, episode) counted since the world
        was built or last restarted; the envs call this on seeding, so a re-seeded env replays its ids.
        """
        self.episode_index[:] = 0

    def reset(self, env_ids, scenarios: list[Scenario]) -> None:
        """Start a new episode in each env of ``env_ids`` from the matching scenario."""
        cfg, k = self.cfg, self.cfg.max_humans
        for i, sc in zip(env_ids, scenarios):
            if sc.num_humans > k:
                raise ValueError(f"Scenario has {sc.num_humans} humans; max_humans={k}")
            if sc.num_boxes > cfg.max_boxes:
                raise ValueError(f"Scenario has {sc.num_boxes} boxes; this env holds at most num_boxes[1]={cfg.max_boxes}")
            self.robot_position[i] = sc.robot_position
            self.robot_heading[i] = sc.robot_heading
            self.robot_goal[i] = sc.robot_goal
            self.robot_v[i] = self.robot_w[i] = 0.0
            self.step_count[i] = 0
            self.episode_index[i] += 1
            self.path_length[i] = 0.0
            self.min_human_distance[i] = np.inf
            self.intrusion_steps[i] = 0
            for flag in self.outcome.values():
                flag[i] = False
            self.goal_distance[i] = np.linalg.norm(sc.robot_goal - sc.robot_position)
            nw = self.num_walls
            self.boxes[i, nw:] = 0.0
            self.boxes[i, nw : nw + sc.num_boxes] = sc.boxes
            self.num_static[i] = nw + sc.num_boxes
            self.crowd.reset(i, sc)
            self.prev_agents_position[i] = self.agents_position()[i]
        if len(self._box_shapes) > cfg.max_cached_shapes:
            self._rebuild_pybullet()  # bounds the memory of shapes PyBullet cannot free
        else:
            for i in env_ids:
                self._dress(i)
        self._sync_bodies(env_ids)

    def _dress(self, i: int) -> None:
        """Make env ``i``'s PyBullet bodies match its state: boxes, human colours, parking, goal marker."""
        cl = self.client
        self._set_boxes(i, self.boxes[i, self.num_walls : self.num_static[i]])
        ox, oy = self.offsets[i]
        h = int(self.crowd.num_humans[i])
        for j, body in enumerate(self.human_bodies[i]):
            if j < h:
                p.changeVisualShape(body, -1, rgbaColor=stiffness_colour(self.crowd.stiffness[i, j]), physicsClientId=cl)
            else:
                p.resetBasePositionAndOrientation(body, (ox, oy, _PARK_Z), (0, 0, 0, 1), physicsClientId=cl)
                self._human_body_xy[i, j] = np.inf
        gx, gy = self.robot_goal[i]
        p.resetBasePositionAndOrientation(self.goal_bodies[i], (ox + gx, oy + gy, 0.005), (0, 0, 0, 1),
                                          physicsClientId=cl)

    def _rebuild_pybullet(self) -> None:
        """A fresh PyBullet client holding the current state of every env."""
        p.disconnect(self.client)
        self.client = p.connect(p.DIRECT)
        self._build_bodies(wall_boxes(self.cfg))
        for i in range(self.num_envs):
            self._dress(i)
        self._sync_bodies(range(self.num_envs), everything=True)

    # ------------------------------------------------------------------- step
    def apply_action(self, action: np.ndarray) -> None:
        """Update ``(v, omega)`` from ``action`` (``[N]`` int in [0, 9) or ``[N, 2]`` float)."""
        self.robot_v, self.robot_w = unicycle_speeds(self.cfg, self.robot_v, self.robot_w, action)

    def human_surface_distance(self) -> np.ndarray:
        """``[N]`` closest robot-to-human surface distance (``inf`` without humans)."""
        d = np.linalg.norm(self.crowd.position - self.robot_position[:, None], axis=-1)
        d = d - self.cfg.human_radius - self.cfg.robot_radius
        return np.where(self.crowd.present, d, np.inf).min(axis=1)

    def step(self, action: np.ndarray) -> dict[str, np.ndarray]:
        """Advance every env by ``dt``; return ``reward``, ``terminated`` and ``truncated``, each ``[N]``.

        Rewards use the state after the action (no lag); the step's outcome flags are in
        ``self.outcome``. Checked in HEIGHT's order: timeout, collision, goal, danger, potential.
        """
        cfg, envs = self.cfg, np.arange(self.num_envs)
        self.prev_agents_position = self.agents_position()
        self.apply_action(action)
        # humans react to the robot's position now and the velocity it is about to move with
        _, robot_velocity, position, heading = unicycle_move(cfg, self.robot_position, self.robot_heading,
                                                             self.robot_v, self.robot_w)
        self.crowd.step(self.robot_position, robot_velocity, envs)
        self.robot_heading, self.robot_position = heading, position
        self.step_count += 1
        self.path_length += np.abs(self.robot_v) * cfg.dt
        self._sync_bodies(envs)

        contacts = self.robot_contacts(envs)
        d_min = self.human_surface_distance()
        self.min_human_distance = np.minimum(self.min_human_distance, d_min)
        self.intrusion_steps += d_min < cfg.intrusion_dist
        goal_dist = np.linalg.norm(self.robot_goal - self.robot_position, axis=1)

        timeout = self.step_count >= cfg.max_steps
        collision_human = contacts["collision_human"] & ~timeout
        collision_obstacle = contacts["collision_obstacle"] & ~timeout & ~collision_human
        collision = collision_human | collision_obstacle
        success = (goal_dist < cfg.goal_tolerance) & ~timeout & ~collision

        reward = step_reward(cfg, progress=potential_reward(cfg, self.goal_distance, goal_dist), d_min=d_min,
                             v=self.robot_v, w=self.robot_w, collision=collision, success=success, timeout=timeout)
        self.goal_distance = goal_dist

        for name, flag in zip(OUTCOMES, (success, collision_human, collision_obstacle, timeout)):
            self.outcome[name] = flag
        terminated = collision | success
        return {"reward": reward, "terminated": terminated, "truncated": timeout}

    # ---------------------------------------------------------- observations
    def agents_position(self) -> np.ndarray:
        """``[N, K+1, 2]`` arena-frame positions, robot in slot 0 (zeros for absent humans)."""
        return np.concatenate([self.robot_position[:, None], self.crowd.position], axis=1)

    def lidar(self) -> np.ndarray:
        """``[N, R]`` ranges; ray ``k`` at ``heading + k * 2 pi / R`` (counter-clockwise)."""
        return cast_rays(self.robot_position, self.robot_heading, self.ray_angles, self.boxes,
                         self.num_static, self.cfg.lidar_range)

    def human_visible(self) -> np.ndarray:
        """``[N, K]`` bool: present and in line of sight of the robot (not behind boxes or walls)."""
        return line_of_sight(self.robot_position, self.crowd.position, self.crowd.present, self.boxes, self.num_static)

    def observe(self) -> dict[str, np.ndarray]:
        """All observation, ground-truth and episode arrays (see :mod:`prism_rl.keys` for meanings)."""
        cfg, n, k = self.cfg, self.num_envs, self.cfg.max_humans
        crowd = self.crowd
        c, s = np.cos(self.robot_heading)[:, None], np.sin(self.robot_heading)[:, None]
        rel = crowd.position - self.robot_position[:, None]
        rel_x, rel_y = c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]
        vel_x = c * crowd.velocity[..., 0] + s * crowd.velocity[..., 1]
        vel_y = -s * crowd.velocity[..., 0] + c * crowd.velocity[..., 1]
        rows = np.stack([rel_x, rel_y, vel_x, vel_y], axis=-1)
        visible = self.human_visible()
        key = np.where(visible, np.hypot(rel_x, rel_y), np.inf)
        order = np.argsort(key, axis=1, kind="stable")
        mask = np.take_along_axis(visible, order, axis=1)
        humans = np.where(mask[..., None], np.take_along_axis(rows, order[..., None], axis=1), 0.0)
        slots = np.where(mask, order + 1, -1)

        agents_pos = self.agents_position()
        valid = np.concatenate([np.ones((n, 1), bool), crowd.present], axis=1)
        uid = (self.episode_index * n + np.arange(n)) * (k + 1)
        ids = np.where(valid, uid[:, None] + np.arange(k + 1), -1)
        steps = np.maximum(self.step_count, 1)
        return {
            "robot": np.concatenate(
                [self.robot_position, self.robot_goal, self.robot_heading[:, None]], axis=1),
            "robot_velocity": np.stack([self.robot_v, self.robot_w], axis=1),
            "humans": humans,
            "human_mask": mask,
            "human_slot": slots,
            "lidar": self.lidar(),
            "agents_position": agents_pos,
            "agents_velocity": (agents_pos - self.prev_agents_position) / cfg.dt,
            "agents_valid": valid,
            "agents_observed": np.concatenate([np.ones((n, 1), bool), visible], axis=1),
            "agents_id": ids,
            "agents_stiffness": np.concatenate([np.full((n, 1), np.nan), crowd.stiffness], axis=1),
            "agents_sees_robot": np.concatenate([np.zeros((n, 1), bool), crowd.sees_robot], axis=1),
            "time_left": 1.0 - self.step_count / cfg.max_steps,
            **{name: flag.copy() for name, flag in self.outcome.items()},
            "nav_time": self.step_count * cfg.dt,
            "path_length": self.path_length.copy(),
            "min_human_distance": np.where(np.isinf(self.min_human_distance), np.nan, self.min_human_distance),
            "intrusion_ratio": np.where(self.step_count > 0, self.intrusion_steps / steps, 0.0),
        }

    # ----------------------------------------------------------------- render
    def render(self, i: int = 0, width: int = 256, height: int = 256) -> np.ndarray:
        """Top-down RGB image ``[height, width, 3]`` uint8 of env ``i`` from a PyBullet camera."""
        cfg = self.cfg
        self._sync_bodies([i], everything=True)
        ox, oy = self.offsets[i]
        eye_z = 10.0 * cfg.arena_size  # far away and narrow: close to an orthographic view
        half_view = cfg.arena_size / 2 + cfg.wall_thickness
        fov = float(np.degrees(2 * np.arctan(half_view / eye_z)))
        view = p.computeViewMatrix([ox, oy, eye_z], [ox, oy, 0.0], [0.0, 1.0, 0.0])
        # the far plane just below the floor hides the parked (absent) humans under it
        proj = p.computeProjectionMatrixFOV(fov, width / height, 0.1, eye_z + 1.0)
        _, _, rgba, _, _ = p.getCameraImage(width, height, view, proj, renderer=p.ER_TINY_RENDERER,
                                            physicsClientId=self.client)
        return np.reshape(np.asarray(rgba, dtype=np.uint8), (height, width, 4))[..., :3].copy()

    def close(self) -> None:
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None
