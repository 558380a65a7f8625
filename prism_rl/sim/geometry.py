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

    Boxes in the outer loop, rays in the inner one: each box's slab bounds are computed once per
    env and the inner loop runs over contiguous ray arrays (the same arithmetic per ray-box pair
    as :func:`_ray_box`, so the same ranges, bit for bit).
    """
    n = origins.shape[0]
    r = ray_angles.shape[0]
    out = np.empty((n, r))
    dxs = np.empty(r)
    dys = np.empty(r)
    for i in range(n):
        ox = origins[i, 0]
        oy = origins[i, 1]
        for k in range(r):
            a = headings[i] + ray_angles[k]
            dxs[k] = np.cos(a)
            dys[k] = np.sin(a)
            out[i, k] = max_range
        for b in range(num_boxes[i]):
            lx = boxes[i, b, 0] - boxes[i, b, 2] - ox
            hx = boxes[i, b, 0] + boxes[i, b, 2] - ox
            ly = boxes[i, b, 1] - boxes[i, b, 3] - oy
            hy = boxes[i, b, 1] + boxes[i, b, 3] - oy
            for k in range(r):
                dx = dxs[k]
                dy = dys[k]
                if abs(dx) < _EPS:  # parallel to the x slab: inside it or a miss
                    if lx > 0.0 or hx < 0.0:
                        continue
                    tmin = -np.inf
                    tmax = np.inf
                else:
                    tmin = lx / dx
                    tmax = hx / dx
                    if tmin > tmax:
                        tmin, tmax = tmax, tmin
                if abs(dy) < _EPS:
                    if ly > 0.0 or hy < 0.0:
                        continue
                else:
                    t1 = ly / dy
                    t2 = hy / dy
                    if t1 > t2:
                        t1, t2 = t2, t1
                    tmin = max(tmin, t1)
                    tmax = min(tmax, t2)
                if tmax < tmin or tmax < 0.0:
                    continue
                t = max(tmin, 0.0)  # an origin inside the box hits it at distance 0
                if t < out[i, k]:
                    out[i, k] = t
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


@numba.njit(cache=True)
def _gaps_at_least(a, b, threshold):
    """``[P]`` bool: box ``a[p]`` is at least ``threshold`` from every box of ``b`` (:func:`box_gap`)."""
    n = a.shape[0]
    out = np.ones(n, dtype=np.bool_)
    for p in range(n):
        for q in range(b.shape[0]):
            dx = abs(a[p, 0] - b[q, 0]) - (a[p, 2] + b[q, 2])
            dy = abs(a[p, 1] - b[q, 1]) - (a[p, 3] + b[q, 3])
            mx = max(dx, 0.0)
            my = max(dy, 0.0)
            if np.sqrt(mx * mx + my * my) + min(max(dx, dy), 0.0) < threshold:
                out[p] = False
                break
    return out


def clear_of_boxes(points: np.ndarray, boxes: np.ndarray, clearance: float) -> np.ndarray:
    """``[P]`` bool: the point is at least ``clearance`` from every box surface (True without boxes).

    The same test as ``point_box_distance(points, boxes).min(axis=1) >= clearance``, bit for bit,
    compiled and without ``[P, B]`` temporaries (it runs on every new human goal and scenario draw).

    Args:
        points: ``[P, 2]``.
        boxes: ``[B, 4]`` as ``(cx, cy, half_width, half_height)``.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    as_boxes = np.zeros((len(points), 4))  # a point is a box of zero size
    as_boxes[:, :2] = points
    return _gaps_at_least(as_boxes, np.ascontiguousarray(boxes, dtype=np.float64).reshape(-1, 4), float(clearance))


def boxes_apart(a: np.ndarray, b: np.ndarray, gap: float) -> np.ndarray:
    """``[P]`` bool: ``box_gap(a, b).min(axis=1) >= gap`` (True when ``b`` is empty), compiled."""
    return _gaps_at_least(np.ascontiguousarray(a, dtype=np.float64).reshape(-1, 4),
                          np.ascontiguousarray(b, dtype=np.float64).reshape(-1, 4), float(gap))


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
