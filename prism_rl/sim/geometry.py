"""Analytic 2-D ray casting and line of sight against axis-aligned boxes (numba-compiled).

The arena's static geometry (walls and furniture) is a set of axis-aligned boxes, each stored as
``(cx, cy, half_width, half_height)``. PyBullet's ``rayTestBatch`` over the same primitives costs
~5 us per ray on the development machine; these kernels give the same ranges (a test checks
agreement within 1 mm against ``rayTestBatch`` on random scenes) at a small fraction of the cost.

All functions are batched over envs: ``boxes`` is ``[N, B, 4]`` with ``num_boxes`` ``[N]`` valid
rows per env (the rest is padding and ignored).
"""

from __future__ import annotations

import numba
import numpy as np

_EPS = 1e-12


@numba.njit(cache=True, inline="always")
def _slab(d, lo, hi, tmin, tmax):
    """Clip the ray interval ``[tmin, tmax]`` to one axis' slab ``[lo, hi]`` (coordinates relative to the origin)."""
    if abs(d) < _EPS:
        if lo > 0.0 or hi < 0.0:
            return 1.0, 0.0  # parallel and outside: empty interval
        return tmin, tmax
    t1 = lo / d
    t2 = hi / d
    if t1 > t2:
        t1, t2 = t2, t1
    return max(tmin, t1), min(tmax, t2)


@numba.njit(cache=True, inline="always")
def _ray_box(ox, oy, dx, dy, cx, cy, hw, hh):
    """Distance along the unit ray (ox, oy) + t (dx, dy) to the box, ``inf`` on a miss.

    A ray whose origin lies inside the box hits it at distance 0.
    """
    tmin, tmax = _slab(dx, cx - hw - ox, cx + hw - ox, -np.inf, np.inf)
    tmin, tmax = _slab(dy, cy - hh - oy, cy + hh - oy, tmin, tmax)
    if tmax < tmin or tmax < 0.0:
        return np.inf
    return max(tmin, 0.0)


@numba.njit(cache=True)
def cast_rays(origins, headings, ray_angles, boxes, num_boxes, max_range):
    """LiDAR ranges ``[N, R]`` in metres, capped at ``max_range``.

    Args:
        origins: ``[N, 2]`` ray origins (the robot centres).
        headings: ``[N]`` robot headings (rad); ray ``k`` points at ``heading + ray_angles[k]``.
        ray_angles: ``[R]`` ray directions relative to the heading (rad).
        boxes: ``[N, B, 4]`` boxes ``(cx, cy, half_width, half_height)``.
        num_boxes: ``[N]`` number of valid boxes per env.
        max_range: range reported for rays that hit nothing.
    """
    n = origins.shape[0]
    r = ray_angles.shape[0]
    out = np.empty((n, r))
    for i in range(n):
        ox = origins[i, 0]
        oy = origins[i, 1]
        for k in range(r):
            a = headings[i] + ray_angles[k]
            dx = np.cos(a)
            dy = np.sin(a)
            best = max_range
            for b in range(num_boxes[i]):
                t = _ray_box(ox, oy, dx, dy, boxes[i, b, 0], boxes[i, b, 1], boxes[i, b, 2], boxes[i, b, 3])
                if t < best:
                    best = t
            out[i, k] = best
    return out


@numba.njit(cache=True)
def line_of_sight(origins, targets, target_valid, boxes, num_boxes):
    """``[N, K]`` bool: True where the segment origin -> target crosses no box.

    Args:
        origins: ``[N, 2]`` viewpoints (the robot centres).
        targets: ``[N, K, 2]`` points to test (human centres).
        target_valid: ``[N, K]`` bool; invalid targets are reported not visible.
        boxes, num_boxes: as in :func:`cast_rays`.
    """
    n, k = targets.shape[0], targets.shape[1]
    out = np.zeros((n, k), dtype=np.bool_)
    for i in range(n):
        ox = origins[i, 0]
        oy = origins[i, 1]
        for j in range(k):
            if not target_valid[i, j]:
                continue
            vx = targets[i, j, 0] - ox
            vy = targets[i, j, 1] - oy
            dist = np.sqrt(vx * vx + vy * vy)
            if dist < _EPS:
                out[i, j] = True
                continue
            dx = vx / dist
            dy = vy / dist
            visible = True
            for b in range(num_boxes[i]):
                t = _ray_box(ox, oy, dx, dy, boxes[i, b, 0], boxes[i, b, 1], boxes[i, b, 2], boxes[i, b, 3])
                if t < dist:
                    visible = False
                    break
            out[i, j] = visible
    return out


def point_box_distance(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Distance from each point to each box surface (negative depth inside), ``[P, B]``.

    Args:
        points: ``[P, 2]``.
        boxes: ``[B, 4]`` as ``(cx, cy, half_width, half_height)``.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    boxes = np.asarray(boxes, dtype=float).reshape(-1, 4)
    d = np.abs(points[:, None, :] - boxes[None, :, :2]) - boxes[None, :, 2:]
    outside = np.linalg.norm(np.maximum(d, 0.0), axis=-1)
    inside = np.minimum(d.max(axis=-1), 0.0)
    return outside + inside


def box_gap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Clearance between boxes ``a`` ``[P, 4]`` (or ``[4]``) and ``b`` ``[B, 4]``, ``[P, B]`` (or ``[B]``).

    Negative where they overlap (the overlap depth along the shallower axis).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float).reshape(-1, 4)
    single = a.ndim == 1
    a = a.reshape(-1, 4)
    d = np.abs(a[:, None, :2] - b[None, :, :2]) - (a[:, None, 2:] + b[None, :, 2:])
    gap = np.linalg.norm(np.maximum(d, 0.0), axis=-1) + np.minimum(d.max(axis=-1), 0.0)
    return gap[0] if single else gap
