"""Every number of the crowd simulator, in one dataclass, plus the five evaluation settings.

``SimConfig`` is the schema behind ``CrowdNavEnv(**overrides)`` and the YAML files in ``conf/env/``.
Units: metres, seconds, radians. Defaults follow the PRISM paper and HEIGHT (REFERENCE sections 1-3).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

#: setting name -> (human count range, box count range), both inclusive (paper section 4.1).
SETTINGS: dict[str, dict[str, tuple[int, int]]] = {
    "train": {"num_humans": (5, 9), "num_boxes": (8, 12)},
    "less_crowded": {"num_humans": (0, 4), "num_boxes": (8, 12)},
    "more_crowded": {"num_humans": (10, 14), "num_boxes": (8, 12)},
    "less_constrained": {"num_humans": (5, 9), "num_boxes": (3, 7)},
    "more_constrained": {"num_humans": (5, 9), "num_boxes": (13, 17)},
}

ACTION_SPACES = ("discrete", "continuous")


@dataclass
class SimConfig:
    """Configuration of one batch of crowd-navigation arenas.

    Fields are grouped by concern; every one can be overridden by keyword in ``CrowdNavEnv``.
    """

    # --- scenario ranges (set by ``setting``; inclusive integer ranges) ---
    setting: str = "train"
    num_humans: tuple[int, int] = (5, 9)
    num_boxes: tuple[int, int] = (8, 12)
    #: K: human slots in every observation; the largest crowd any setting uses.
    max_humans: int = 14

    # --- arena ---
    arena_size: float = 9.0  #: square side; walls' inner faces at +-arena_size / 2
    wall_thickness: float = 0.2
    wall_height: float = 1.0
    #: distance between tiled arenas in the shared PyBullet client (> arena + 2 walls: never touch)
    tile_spacing: float = 20.0
    #: PyBullet cannot free collision shapes; past this many cached box shapes (~4.6 kB each) the
    #: client is rebuilt from the current state
    max_cached_shapes: int = 20000

    # --- time ---
    dt: float = 0.1
    time_limit: float = 50.0

    # --- robot (Turtlebot-like unicycle) ---
    robot_radius: float = 0.18
    robot_height: float = 0.4
    v_max: float = 0.5  #: v in [-v_max, v_max]
    w_max: float = 1.0  #: omega in [-w_max, w_max]
    goal_tolerance: float = 0.3
    goal_distance: tuple[float, float] = (5.0, 6.0)
    #: robot start and goal are at least this far from any box surface (and from the walls)
    robot_box_clearance: float = 0.4
    action_space: str = "discrete"
    #: discrete action i changes (v, omega) by (action_dv[i // 3], action_dw[i % 3])
    action_dv: tuple[float, float, float] = (-0.05, 0.0, 0.05)
    action_dw: tuple[float, float, float] = (-0.1, 0.0, 0.1)

    # --- LiDAR (static geometry only, as in HEIGHT) ---
    lidar_rays: int = 180
    lidar_range: float = 25.0

    # --- furniture boxes: sides ~ N(mean, std) clipped, >= box_gap apart, relaxed on failure ---
    box_side_mean: float = 1.0
    box_side_std: float = 0.6
    box_side_min: float = 0.1
    box_side_max: float = 5.0
    box_height: float = 0.8
    #: sides are rounded to this grid so PyBullet box shapes can be cached (it cannot free them)
    box_resolution: float = 0.01
    box_gap: float = 1.0
    #: tries per box before one relaxation step (gap halves, then sides shrink by ``box_shrink``)
    box_tries: int = 100
    box_gap_halvings: int = 3
    box_shrink: float = 0.8
    box_shrinks: int = 2
    #: whole-scenario attempts (boxes + robot + humans) before a clear error
    scenario_attempts: int = 20

    # --- humans (ORCA through pyrvo) ---
    human_radius: float = 0.3  #: physics and ORCA radius (the safety buffer is added in ORCA)
    human_height: float = 1.7
    human_max_speed: float = 0.5  #: also the preferred speed
    human_max_neighbors: int = 10
    stiffness_range: tuple[float, float] = (0.0, 1.0)  #: mu ~ U[lo, hi]
    #: (mu = 0 aggressive, mu = 1 cautious), linearly interpolated (paper eq. 5)
    time_horizon: tuple[float, float] = (2.0, 10.0)  #: for agents and for obstacles
    safety_buffer: tuple[float, float] = (0.0, 0.15)
    neighbor_dist: tuple[float, float] = (2.0, 10.0)
    #: fraction of humans that see the robot as an ORCA agent (HEIGHT used 0.2)
    robot_visible_fraction: float = 1.0
    circle_radius: float = 3.8  #: circle-crossing radius around the arena centre
    circle_noise: float = 0.5  #: uniform noise on start and goal coordinates
    human_goal_tolerance: float = 0.3
    stuck_speed: float = 0.1  #: a human whose mean speed over ``stuck_window`` is below is stuck
    stuck_window: float = 2.0
    #: clearance of human starts from the robot's start and goal, and between humans
    human_spawn_clearance: float = 0.5
    #: surface gap between a human start or goal and any box or wall
    human_box_clearance: float = 0.1
    human_tries: int = 200

    # --- reward (HEIGHT, REFERENCE section 2; checked in this order) ---
    reward_timeout: float = 0.0
    reward_collision: float = -20.0
    reward_goal: float = 20.0
    discomfort_dist: float = 0.25  #: surface distance to a human below which the danger term applies
    discomfort_factor: float = 10.0  #: danger = (d_min - discomfort_dist) * factor * dt
    potential_factor: float = 2.0
    potential_clip: float = 0.1
    spin_penalty: float = 0.05  #: -spin_penalty * omega^2, capped at spin_penalty_cap
    spin_penalty_cap: float = 0.05
    back_penalty: float = 0.1  #: -back_penalty * |v| when v < 0
    time_penalty: float = 0.025

    # --- episode statistics ---
    intrusion_dist: float = 0.25  #: a step counts as an intrusion below this surface distance

    @property
    def max_steps(self) -> int:
        return int(round(self.time_limit / self.dt))

    @property
    def max_boxes(self) -> int:
        return self.num_boxes[1]

    def validate(self) -> "SimConfig":
        """Check every field; raise ``ValueError`` naming the field and the allowed values."""
        if self.setting not in SETTINGS and self.setting != "custom":
            raise ValueError(
                f"setting={self.setting!r} is unknown; valid settings: {', '.join(SETTINGS)} (or 'custom')"
            )
        for name in ("num_humans", "num_boxes"):
            lo, hi = getattr(self, name)
            if int(lo) != lo or int(hi) != hi:
                raise ValueError(f"{name}={getattr(self, name)} must be a pair of integers (min, max)")
            if lo < 0 or hi < 0:
                raise ValueError(f"{name}={getattr(self, name)}: counts must be >= 0")
            if lo > hi:
                raise ValueError(f"{name}={getattr(self, name)}: min must be <= max")
        if self.num_humans[1] > self.max_humans:
            raise ValueError(
                f"num_humans={self.num_humans}: max must be <= max_humans={self.max_humans} (the observation's K)"
            )
        if self.action_space not in ACTION_SPACES:
            raise ValueError(f"action_space={self.action_space!r}; allowed: {', '.join(ACTION_SPACES)}")
        positive = (
            "arena_size", "dt", "time_limit", "robot_radius", "v_max", "w_max", "goal_tolerance",
            "lidar_range", "human_radius", "human_max_speed", "box_side_mean", "box_side_min",
            "tile_spacing", "stuck_window",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}={getattr(self, name)} must be > 0")
        if self.lidar_rays < 1:
            raise ValueError(f"lidar_rays={self.lidar_rays} must be >= 1")
        if not 0.0 <= self.robot_visible_fraction <= 1.0:
            raise ValueError(f"robot_visible_fraction={self.robot_visible_fraction} must be in [0, 1]")
        lo, hi = self.stiffness_range
        if not 0.0 <= lo <= hi <= 1.0:
            raise ValueError(f"stiffness_range={self.stiffness_range} must satisfy 0 <= lo <= hi <= 1")
        lo, hi = self.goal_distance
        if not 0 < lo <= hi:
            raise ValueError(f"goal_distance={self.goal_distance} must satisfy 0 < min <= max")
        if self.tile_spacing < self.arena_size + 2 * self.wall_thickness + 1.0:
            raise ValueError(
                f"tile_spacing={self.tile_spacing} must exceed arena_size + 2 * wall_thickness + 1 "
                "so tiled arenas never touch"
            )
        if len(self.action_dv) != 3 or len(self.action_dw) != 3:
            raise ValueError("action_dv and action_dw must each hold 3 values (9 discrete actions)")
        return self


def make_config(setting: str = "train", **overrides) -> SimConfig:
    """``SimConfig`` for a named setting with keyword overrides, validated.

    Raises:
        ValueError: unknown setting (the message lists the valid ones) or a bad field value.
        TypeError: an override that is not a ``SimConfig`` field (the message lists close names).
    """
    if setting not in SETTINGS and setting != "custom":
        raise ValueError(f"setting={setting!r} is unknown; valid settings: {', '.join(SETTINGS)} (or 'custom')")
    names = {f.name for f in dataclasses.fields(SimConfig)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise TypeError(f"unknown env option(s) {unknown}; valid options: {', '.join(sorted(names))}")
    values = dict(SETTINGS.get(setting, {}))
    values.update(overrides)
    for name in ("num_humans", "num_boxes", "goal_distance", "stiffness_range", "time_horizon",
                 "safety_buffer", "neighbor_dist", "action_dv", "action_dw"):
        if name in values:
            values[name] = tuple(values[name])
    return SimConfig(setting=setting, **values).validate()


def lerp(pair: tuple[float, float], mu):
    """Linear interpolation ``mu * pair[1] + (1 - mu) * pair[0]`` (paper eq. 5)."""
    return pair[0] + (pair[1] - pair[0]) * mu


__all__ = ["SETTINGS", "ACTION_SPACES", "SimConfig", "make_config", "lerp"]
