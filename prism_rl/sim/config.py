"""Every number of the crowd simulator, in one dataclass, plus the five evaluation settings.

``SimConfig`` is the schema behind ``CrowdNavEnv(**overrides)`` and the YAML files in ``conf/env/``.
Units: metres, seconds, radians. Defaults follow the PRISM paper (Chen, Taketsugu and Ukita, "PRISM: Predictive Representation of
Interaction Style and Motion for Social Robot Navigation") and HEIGHT (Liu et al., "HEIGHT: Heterogeneous
Interaction Graph Transformer for Robot Navigation in Crowded and Constrained Environments", 2024), with
ORCA humans (van den Berg et al., "Reciprocal n-Body Collision Avoidance", 2011).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from prism_rl.validation import Checker, ConfigError, UnknownFieldError, unknown_fields

#: setting name -> (human count range, box count range), both inclusive (paper section 4.1).
SETTINGS: dict[str, dict[str, tuple[int, int]]] = {
    "train": {"num_humans": (5, 9), "num_boxes": (8, 12)},
    "less_crowded": {"num_humans": (0, 4), "num_boxes": (8, 12)},
    "more_crowded": {"num_humans": (10, 14), "num_boxes": (8, 12)},
    "less_constrained": {"num_humans": (5, 9), "num_boxes": (3, 7)},
    "more_constrained": {"num_humans": (5, 9), "num_boxes": (13, 17)},
}

ACTION_SPACES = ("discrete", "continuous")

#: regime name -> the SimConfig values it sets (mirrored by ``conf/regime/<name>.yaml``). A regime is the
#: task's "who reacts to the robot, how far it goes" around the five density settings; ``make_config``
#: applies it under the setting's counts, and explicit overrides win over it.
#:
#: - ``default``: the project's defaults (every human sees the robot, goals 5-6 m away);
#: - ``paper``: HEIGHT's released config as the PRISM paper's Table 2 implies it (HEIGHT's released config):
#:   only 20 % of the humans react to the robot, goals 7-9 m away (longer episodes, more human
#:   collisions than obstacle collisions for a HEIGHT policy); chosen with the headroom probe
#:   (``docs/headroom``).
REGIMES: dict[str, dict[str, Any]] = {
    "default": {"robot_visible_fraction": 1.0, "goal_distance": (5.0, 6.0)},
    "paper": {"robot_visible_fraction": 0.2, "goal_distance": (7.0, 9.0)},
}


@dataclass
class SimConfig:
    """Configuration of one batch of crowd-navigation arenas.

    Fields are grouped by concern; every one can be overridden by keyword in ``CrowdNavEnv``.
    """

    # --- scenario ranges (set by ``setting``; inclusive integer ranges) ---
    setting: str = "train"
    #: the regime whose values :func:`make_config` applied (:data:`REGIMES`); a label here
    regime: str = "default"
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

    # --- reward (HEIGHT's reward; checked in this order) ---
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

    def __post_init__(self) -> None:
        self.validate()

    def validate(self, prefix: str = "") -> "SimConfig":
        """Check every field (:mod:`prism_rl.validation`): types and finiteness from the annotations,
        then ranges, ordered pairs and the rules between fields; raise one
        :class:`~prism_rl.validation.ConfigError` naming each bad field, its value and what is allowed.
        ``prefix`` is the config's path in messages (``"env."`` under ``prism-train``)."""
        c = Checker(self, prefix)
        c.types()
        c.require(self.setting in SETTINGS or self.setting == "custom", "setting",
                  f"is unknown; valid settings: {', '.join(SETTINGS)} (or 'custom')")
        c.one_of("regime", tuple(REGIMES))
        for name in ("num_humans", "num_boxes"):
            c.ordered(name, lo=0)
        c.at_least("max_humans", 1)
        if c.ok("num_humans", "max_humans"):
            c.require(self.num_humans[1] <= self.max_humans, "num_humans",
                      f"max must be <= max_humans={self.max_humans} (the observation's K)")
        c.one_of("action_space", ACTION_SPACES)
        c.positive("arena_size", "wall_thickness", "wall_height", "tile_spacing", "dt",
                   "time_limit", "robot_radius", "robot_height", "v_max", "w_max", "goal_tolerance",
                   "lidar_rays", "lidar_range", "box_side_mean", "box_height", "box_tries",
                   "scenario_attempts", "human_radius", "human_height", "human_max_speed",
                   "human_goal_tolerance", "stuck_window", "human_tries")
        c.nonnegative("max_cached_shapes", "robot_box_clearance", "box_side_std", "box_resolution", "box_gap", "box_gap_halvings",
                      "box_shrinks", "human_max_neighbors", "circle_radius", "circle_noise", "stuck_speed",
                      "human_spawn_clearance", "human_box_clearance", "discomfort_dist", "discomfort_factor",
                      "potential_factor", "potential_clip", "spin_penalty", "spin_penalty_cap", "back_penalty",
                      "time_penalty", "intrusion_dist")
        c.in_range("box_shrink", 0.0, 1.0, lo_open=True)
        c.in_range("robot_visible_fraction", 0.0, 1.0)
        c.ordered("stiffness_range", lo=0.0, hi=1.0)
        c.ordered("goal_distance", lo=0.0, lo_open=True)
        c.positive("box_side_min", "box_side_max")
        # (aggressive mu = 0, cautious mu = 1): the cautious end is the larger one (paper eq. 5)
        what = ("aggressive", "cautious")
        c.ordered("time_horizon", lo=0.0, lo_open=True, what=what)
        c.ordered("safety_buffer", lo=0.0, what=what)
        c.ordered("neighbor_dist", lo=0.0, lo_open=True, what=what)
        c.done()
        # ---- rules between fields (every field is well typed and in range here)
        half = self.arena_size / 2
        c.require(self.box_side_min <= self.box_side_max, "box_side_min",
                  f"must be <= box_side_max={self.box_side_max}")
        c.require(self.box_side_min < self.arena_size, "box_side_min", f"must be < arena_size={self.arena_size}")
        c.require(self.box_resolution <= self.box_side_min, "box_resolution",
                  f"must be <= box_side_min={self.box_side_min} (sides are rounded to this grid)")
        c.require(self.time_limit >= self.dt, "time_limit", f"must be >= dt={self.dt} (at least one step)")
        c.require(self.stuck_window >= self.dt, "stuck_window", f"must be >= dt={self.dt}")
        c.require(self.goal_tolerance < self.goal_distance[0], "goal_tolerance",
                  f"must be < the smallest goal_distance={self.goal_distance[0]} (else every episode starts at "
                  "its goal)")
        free = half - self.robot_box_clearance - self.robot_radius  # half side of the robot's free square
        c.require(free > 0, "robot_box_clearance",
                  f"+ robot_radius={self.robot_radius} must be < arena_size / 2 = {half} (no room for the robot)")
        if free > 0:
            reach = round(2 * math.sqrt(2) * free, 3)
            c.require(self.goal_distance[0] <= reach, "goal_distance",
                      f"min must be <= {reach} m, the diagonal of the robot's free area in a {self.arena_size} m "
                      "arena")
        c.require(self.human_radius + self.human_box_clearance < half, "human_radius",
                  f"+ human_box_clearance={self.human_box_clearance} must be < arena_size / 2 = {half}")
        c.require(self.circle_radius < half, "circle_radius", f"must be < arena_size / 2 = {half}")
        c.require(self.tile_spacing >= self.arena_size + 2 * self.wall_thickness + 1.0, "tile_spacing",
                  f"must be >= arena_size + 2 * wall_thickness + 1 = {self.arena_size + 2 * self.wall_thickness + 1.0}"
                  " so tiled arenas never touch")
        c.done()
        return self


def make_config(setting: str = "train", **overrides) -> SimConfig:
    """``SimConfig`` for a named setting with keyword overrides, validated.

    ``regime=<name>`` (an override like any other) applies :data:`REGIMES` ``[name]`` first; the
    setting's counts and the other overrides win over it.

    Raises:
        ValueError: unknown setting (the message lists the valid ones) or a bad field value.
        TypeError: an override that is not a ``SimConfig`` field (the message lists close names).
    """
    unknown_fields(SimConfig, overrides, "", what="env option")
    values = dict(REGIMES.get(overrides.get("regime", "default"), {}))  # an unknown regime: SimConfig says so
    values.update(SETTINGS.get(setting, {}))
    values.update(overrides)
    return SimConfig(setting=setting, **values)


def config_from_mapping(env: Any, prefix: str = "env.") -> SimConfig:
    """The validated ``SimConfig`` of a ``conf/env/*.yaml`` mapping (``setting`` plus overrides; a
    ``name`` key is ignored). Errors name the fields under ``prefix`` (``env.dt=inf must be finite``).
    :func:`prism_rl.sim.scenario.env_config` also checks that its scenes can be placed."""
    if not isinstance(env, Mapping):
        raise ConfigError(f"{prefix.rstrip('.')}={env!r} must be a mapping of SimConfig fields")
    values = {k: v for k, v in env.items() if k != "name"}
    setting = values.pop("setting", "train")
    try:
        return make_config(setting, **values)
    except UnknownFieldError as err:
        raise UnknownFieldError(str(err).replace("SimConfig: ", f"{prefix.rstrip('.')}: ", 1)) from None
    except ConfigError as err:
        raise err.prefixed(prefix) from None


def lerp(pair: tuple[float, float], mu):
    """Linear interpolation ``mu * pair[1] + (1 - mu) * pair[0]`` (paper eq. 5)."""
    return pair[0] + (pair[1] - pair[0]) * mu


__all__ = ["SETTINGS", "REGIMES", "ACTION_SPACES", "SimConfig", "make_config", "config_from_mapping", "lerp"]
