"""Episode initial states (``Scenario``) and their seeded sampler.

Coordinates are metres in the arena frame: origin at the arena centre, walls' inner faces at
``+-arena_size / 2``. Boxes are ``(cx, cy, half_width, half_height)``.

Furniture placement (HEIGHT's rule, made to terminate): box sides ~ N(box_side_mean, box_side_std)
clipped to [box_side_min, box_side_max], boxes inside the arena and at least ``box_gap`` apart.
Each box gets ``box_tries`` attempts; when they fail the gap is halved (``box_gap_halvings`` times),
then set to 0 (boxes may touch, never overlap), then the sampled sides shrink by ``box_shrink``
(``box_shrinks`` times). Sides are rounded to ``box_resolution`` (PyBullet shapes are cached by size,
as PyBullet cannot free a collision shape). Relaxations persist for the rest of that scenario. If a box still cannot be
placed, :class:`PlacementError` is raised: the density is infeasible. With the defaults, 17 boxes
(``more_constrained``) always place; 60 boxes raise.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from prism_rl.sim.config import SimConfig, config_from_mapping
from prism_rl.sim.geometry import boxes_apart, clear_of_boxes
from prism_rl.validation import ConfigError


_CHUNK = 16  # candidates drawn and checked at once


class PlacementError(RuntimeError):
    """The requested scene cannot be placed (too many or too large boxes, no free space)."""


@dataclass
class Scenario:
    """One episode's full initial state (arena frame, metres, radians).

    Attributes:
        robot_position: ``[2]``.
        robot_heading: heading in radians.
        robot_goal: ``[2]``.
        human_positions: ``[H, 2]``.
        human_goals: ``[H, 2]``.
        human_stiffness: ``[H]`` social stiffness mu in [0, 1] (0 aggressive, 1 cautious).
        boxes: ``[B, 4]`` furniture ``(cx, cy, half_width, half_height)``.
        human_sees_robot: ``[H]`` bool, whether each human reacts to the robot (default all True).
        seed: seed of the in-episode randomness (new human goals), so a replay is exact.
    """

    robot_position: np.ndarray
    robot_heading: float
    robot_goal: np.ndarray
    human_positions: np.ndarray
    human_goals: np.ndarray
    human_stiffness: np.ndarray
    boxes: np.ndarray
    human_sees_robot: np.ndarray | None = None
    seed: int = 0

    def __post_init__(self):
        self.robot_position = _vec(self.robot_position, (2,), "robot_position")
        self.robot_goal = _vec(self.robot_goal, (2,), "robot_goal")
        self.robot_heading = _number(self.robot_heading, "robot_heading")
        self.human_positions = _rows(self.human_positions, 2, "human_positions", "H")
        h = len(self.human_positions)
        self.human_goals = _vec(self.human_goals, (h, 2), "human_goals")
        self.human_stiffness = _vec(self.human_stiffness, (h,), "human_stiffness")
        if np.any((self.human_stiffness < 0) | (self.human_stiffness > 1)):
            raise ValueError(f"Scenario.human_stiffness must lie in [0, 1], got {self.human_stiffness.tolist()}")
        self.boxes = _rows(self.boxes, 4, "boxes", "B")
        if np.any(self.boxes[:, 2:] <= 0):
            raise ValueError("Scenario.boxes: half_width and half_height (columns 2 and 3) must be > 0, got "
                             f"{self.boxes[np.any(self.boxes[:, 2:] <= 0, axis=1)].tolist()}")
        if self.human_sees_robot is None:
            self.human_sees_robot = np.ones(h, dtype=bool)
        sees = np.asarray(self.human_sees_robot)
        if sees.shape != (h,):
            raise ValueError(f"Scenario.human_sees_robot must have shape [{h}] (one flag per human), got "
                             f"{list(sees.shape)}")
        if sees.dtype != bool and not np.isin(sees, (0, 1)).all():
            raise ValueError(f"Scenario.human_sees_robot must hold booleans (or 0 / 1), got {sees.tolist()}")
        self.human_sees_robot = sees.astype(bool)
        if isinstance(self.seed, bool) or not float(self.seed).is_integer() or not 0 <= int(self.seed) < 2**63:
            raise ValueError(f"Scenario.seed={self.seed!r} must be an integer >= 0")
        self.seed = int(self.seed)

    @property
    def num_humans(self) -> int:
        return len(self.human_positions)

    @property
    def num_boxes(self) -> int:
        return len(self.boxes)

    def check(self, cfg: SimConfig, where: str = "Scenario") -> "Scenario":
        """Refuse a scenario that ``cfg``'s env cannot play: more humans than ``max_humans`` or boxes
        than ``num_boxes[1]`` (the env's slots), robot, goals or humans outside the arena, the robot or
        a human overlapping a box, a box outside the arena. Returns ``self``.

        Raises:
            ValueError: ``<where>.<field>`` and what is wrong (the first problem).
        """
        half = cfg.arena_size / 2
        eps = 1e-9
        if self.num_humans > cfg.max_humans:
            raise ValueError(f"{where}.human_positions: {self.num_humans} humans, but the env has "
                             f"max_humans={cfg.max_humans} slots")
        if self.num_boxes > cfg.max_boxes:
            raise ValueError(f"{where}.boxes: {self.num_boxes} boxes, but the env holds at most "
                             f"num_boxes[1]={cfg.max_boxes}")

        def inside(points, margin, field, what):
            points = np.asarray(points, dtype=float).reshape(-1, 2)
            out = np.flatnonzero(np.any(np.abs(points) > half - margin + eps, axis=1))
            if len(out):
                index = "" if field.startswith("robot") else f"[{out[0]}]"
                raise ValueError(f"{where}.{field}{index}={points[out[0]].tolist()} lies outside the arena ({what} "
                                 f"must have |x|, |y| <= {half - margin:g} = arena_size / 2"
                                 + (f" - {margin:g})" if margin else ")"))

        inside(self.robot_position, cfg.robot_radius, "robot_position", "the robot's centre")
        inside(self.robot_goal, 0.0, "robot_goal", "the goal")
        inside(self.human_positions, cfg.human_radius, "human_positions", "a human's centre")
        inside(self.human_goals, 0.0, "human_goals", "a goal")
        if self.num_boxes:
            extent = np.abs(self.boxes[:, :2]) + self.boxes[:, 2:]
            out = np.flatnonzero(np.any(extent > half + eps, axis=1))
            if len(out):
                raise ValueError(f"{where}.boxes[{out[0]}]={self.boxes[out[0]].tolist()} reaches outside the arena "
                                 f"(|cx| + half side must be <= arena_size / 2 = {half:g})")
            if not clear_of_boxes(self.robot_position[None], self.boxes, cfg.robot_radius - eps)[0]:
                raise ValueError(f"{where}.robot_position={self.robot_position.tolist()} overlaps a box (the robot "
                                 f"needs robot_radius={cfg.robot_radius:g} m of clearance)")
            if self.num_humans:
                clear = clear_of_boxes(self.human_positions, self.boxes, cfg.human_radius - eps)
                bad = np.flatnonzero(~clear)
                if len(bad):
                    raise ValueError(f"{where}.human_positions[{bad[0]}]={self.human_positions[bad[0]].tolist()} "
                                     f"overlaps a box (a human needs human_radius={cfg.human_radius:g} m of clearance)")
        return self


def _number(x, name):
    try:
        value = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"Scenario.{name}={x!r} must be a finite number") from None
    if isinstance(x, bool) or not np.isfinite(value):
        raise ValueError(f"Scenario.{name}={x!r} must be a finite number")
    return value


def _array(x, name):
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"Scenario.{name} must hold numbers, got {x!r}") from None
    return a


def _finite(a, name):
    if not np.isfinite(a).all():
        raise ValueError(f"Scenario.{name} must be finite, got {a.tolist()}")
    return a


def _vec(x, shape, name):
    a = _array(x, name)
    if a.shape != shape:
        raise ValueError(f"Scenario.{name} must have shape {list(shape)}, got {list(a.shape)}")
    return _finite(a, name)


def _rows(x, width, name, rows):
    """``[N, width]`` (an empty sequence is ``[0, width]``), finite."""
    a = _array(x, name)
    if a.size == 0:
        return np.zeros((0, width))
    if a.ndim != 2 or a.shape[1] != width:
        raise ValueError(f"Scenario.{name} must have shape [{rows}, {width}], got {list(a.shape)}")
    return _finite(a, name)


def wall_boxes(cfg: SimConfig) -> np.ndarray:
    """The four walls as boxes ``[4, 4]``, their inner faces at ``+-arena_size / 2``."""
    half, t = cfg.arena_size / 2, cfg.wall_thickness / 2
    long = half + 2 * t
    return np.array(
        [[half + t, 0.0, t, long], [-half - t, 0.0, t, long], [0.0, half + t, long, t], [0.0, -half - t, long, t]]
    )


def place_boxes(rng: np.random.Generator, cfg: SimConfig, count: int) -> np.ndarray:
    """``[count, 4]`` non-overlapping boxes inside the arena (relaxation rule in the module doc)."""
    half = cfg.arena_size / 2
    boxes = np.zeros((0, 4))
    gap, scale = cfg.box_gap, 1.0
    relaxations = [cfg.box_gap / 2 ** (k + 1) for k in range(cfg.box_gap_halvings)] + [0.0]
    shrinks = cfg.box_shrinks
    for index in range(count):
        while True:
            sides = np.clip(rng.normal(cfg.box_side_mean, cfg.box_side_std, size=(cfg.box_tries, 2)),
                            cfg.box_side_min, cfg.box_side_max) * scale
            sides = np.minimum(sides, cfg.arena_size)
            if cfg.box_resolution > 0:
                sides = np.maximum(np.round(sides / cfg.box_resolution), 1) * cfg.box_resolution
            halves = sides / 2
            centres = rng.uniform(-1.0, 1.0, size=(cfg.box_tries, 2)) * (half - halves)
            candidates = np.concatenate([centres, halves], axis=1)
            ok = boxes_apart(candidates, boxes, gap)
            if ok.any():
                boxes = np.concatenate([boxes, candidates[np.argmax(ok)][None]], axis=0)
                break
            if relaxations:
                gap = relaxations.pop(0)
            elif shrinks > 0:
                shrinks -= 1
                scale *= cfg.box_shrink
            else:
                raise PlacementError(
                    f"num_boxes: could not place box {index + 1} of {count} in a {cfg.arena_size} m arena "
                    f"after relaxing box_gap to 0 and shrinking sides to {scale:.2f}x; "
                    f"lower num_boxes (settings use at most 17) or box_side_mean"
                )
    return boxes


def _free(points: np.ndarray, boxes: np.ndarray, clearance: float, half: float) -> np.ndarray:
    """``[P]`` bool: inside the walls by ``clearance`` and at least ``clearance`` from every box."""
    inside = np.all(np.abs(points) <= half - clearance, axis=-1)
    if len(boxes) == 0:
        return inside
    return inside & clear_of_boxes(points, boxes, clearance)


def _place_robot(rng, cfg: SimConfig, boxes):
    half, clear = cfg.arena_size / 2, cfg.robot_box_clearance + cfg.robot_radius
    tries = cfg.human_tries
    starts = rng.uniform(-half, half, size=(tries, 2))
    starts = starts[_free(starts, boxes, clear, half)]
    for start in starts:
        angle = rng.uniform(-np.pi, np.pi, size=tries)
        dist = rng.uniform(*cfg.goal_distance, size=tries)
        goals = start + np.stack([np.cos(angle), np.sin(angle)], axis=1) * dist[:, None]
        ok = np.flatnonzero(_free(goals, boxes, clear, half))
        if len(ok):
            return start, goals[ok[0]]
    return None


def sample_circle_point(rng, cfg: SimConfig, size: int) -> np.ndarray:
    """``[size, 2]`` circle-crossing points with uniform noise (not yet checked for freedom)."""
    angle = rng.uniform(-np.pi, np.pi, size=size)
    ring = np.stack([np.cos(angle), np.sin(angle)], axis=1) * cfg.circle_radius
    return ring + rng.uniform(-cfg.circle_noise, cfg.circle_noise, size=(size, 2))


def _place_humans(rng, cfg: SimConfig, boxes, count, robot_start, robot_goal):
    half = cfg.arena_size / 2
    clear = cfg.human_radius + cfg.human_box_clearance
    keep_off = cfg.human_radius + cfg.robot_radius + cfg.human_spawn_clearance
    apart = 2 * cfg.human_radius + cfg.human_spawn_clearance
    noise, chunk = cfg.circle_noise, _CHUNK
    starts, goals = [], []
    for _ in range(count):
        placed = False
        # circle-crossing candidates first, then uniform free positions; checked a chunk at a time
        for attempt in range(0, 2 * cfg.human_tries, chunk):
            if attempt < cfg.human_tries:
                angle = rng.uniform(-np.pi, np.pi, size=chunk)
                ring = np.stack([np.cos(angle), np.sin(angle)], axis=1) * cfg.circle_radius
                s = ring + rng.uniform(-noise, noise, size=(chunk, 2))
                g = -ring + rng.uniform(-noise, noise, size=(chunk, 2))
            else:
                s, g = rng.uniform(-half, half, size=(2, chunk, 2))
            ok = np.linalg.norm(s - robot_start, axis=1) >= keep_off
            ok &= np.linalg.norm(s - robot_goal, axis=1) >= keep_off
            if starts:
                ok &= np.linalg.norm(s[:, None] - np.asarray(starts)[None], axis=-1).min(axis=1) >= apart
            ok &= _free(s, boxes, clear, half) & _free(g, boxes, clear, half)
            idx = np.flatnonzero(ok)
            if len(idx):
                starts.append(s[idx[0]])
                goals.append(g[idx[0]])
                placed = True
                break
        if not placed:
            return None
    return np.asarray(starts).reshape(-1, 2), np.asarray(goals).reshape(-1, 2)


def sample_scenario(rng: np.random.Generator, cfg: SimConfig) -> Scenario:
    """Draw one episode's initial state from ``cfg``'s ranges.

    Raises:
        PlacementError: the boxes, the robot or the humans cannot be placed within the bounded
            number of attempts (never loops forever).
    """
    for _ in range(cfg.scenario_attempts):
        num_boxes = int(rng.integers(cfg.num_boxes[0], cfg.num_boxes[1] + 1))
        num_humans = int(rng.integers(cfg.num_humans[0], cfg.num_humans[1] + 1))
        boxes = place_boxes(rng, cfg, num_boxes)
        robot = _place_robot(rng, cfg, boxes)
        if robot is None:
            continue
        humans = _place_humans(rng, cfg, boxes, num_humans, *robot)
        if humans is None:
            continue
        lo, hi = cfg.stiffness_range
        return Scenario(
            robot_position=robot[0],
            robot_heading=float(rng.uniform(-np.pi, np.pi)),
            robot_goal=robot[1],
            human_positions=humans[0],
            human_goals=humans[1],
            human_stiffness=rng.uniform(lo, hi, size=num_humans),
            boxes=boxes,
            human_sees_robot=rng.random(num_humans) < cfg.robot_visible_fraction,
            seed=int(rng.integers(2**31 - 1)),
        )
    raise PlacementError(
        f"could not place the robot and {cfg.num_humans} humans among {cfg.num_boxes} boxes in "
        f"{cfg.scenario_attempts} attempts (scenario_attempts); lower num_boxes or num_humans"
    )


def check_placeable(cfg: SimConfig, prefix: str = "") -> None:
    """Draw one scenario at the largest counts (``num_boxes`` and ``num_humans`` maxima, a fixed seed):
    a scene that cannot be placed then is refused now, as a config error, not at the first reset."""
    worst = dataclasses.replace(cfg, num_boxes=(cfg.num_boxes[1],) * 2, num_humans=(cfg.num_humans[1],) * 2)
    try:
        sample_scenario(np.random.default_rng(0), worst)
    except PlacementError as err:
        raise ConfigError(f"{prefix}num_boxes={cfg.num_boxes} with {prefix}num_humans={cfg.num_humans} cannot be "
                          f"placed: {err}") from None


def env_config(env, prefix: str = "env.") -> SimConfig:
    """:func:`~prism_rl.sim.config.config_from_mapping` plus :func:`check_placeable` (a few milliseconds):
    what the commands check an ``env`` mapping with before any work."""
    cfg = config_from_mapping(env, prefix)
    check_placeable(cfg, prefix)
    return cfg
