"""LiDAR and line of sight: hand-computed geometry and agreement with PyBullet's rayTestBatch."""

import numpy as np
import pybullet as p

from prism_rl.sim import World, make_config, sample_scenario, wall_boxes
from prism_rl.sim.geometry import (
    _ray_box,
    box_gap,
    boxes_apart,
    cast_rays,
    clear_of_boxes,
    line_of_sight,
    point_box_distance,
)
from prism_rl.sim.world import _STATIC


def _scan(origin, heading, boxes, rays=4, max_range=25.0):
    boxes = np.asarray(boxes, float).reshape(1, -1, 4)
    angles = np.arange(rays) * 2 * np.pi / rays
    return cast_rays(np.asarray([origin], float), np.array([heading], float), angles, boxes,
                     np.array([boxes.shape[1]]), max_range)[0]


def test_empty_arena_ranges_are_wall_distances():
    cfg = make_config("train")
    walls = wall_boxes(cfg)
    ranges = _scan((0.0, 0.0), 0.0, walls, rays=8)
    half = cfg.arena_size / 2
    expected = [half, half * np.sqrt(2)] * 4
    np.testing.assert_allclose(ranges, expected, atol=1e-9)
    # off-centre origin: +x wall at 4.5 - 1 = 3.5, -x wall at 5.5, +y 4.5 - 2 = 2.5, -y 6.5
    np.testing.assert_allclose(_scan((1.0, 2.0), 0.0, walls), [3.5, 2.5, 5.5, 6.5], atol=1e-9)


def test_box_and_heading():
    box = [[2.0, 0.0, 0.5, 0.25]]  # spans x in [1.5, 2.5], y in [-0.25, 0.25]
    np.testing.assert_allclose(_scan((0.0, 0.0), 0.0, box), [1.5, 25.0, 25.0, 25.0])
    # heading pi/2: ray 0 points +y, ray 3 (at heading + 3 pi / 2) points +x
    np.testing.assert_allclose(_scan((0.0, 0.0), np.pi / 2, box), [25.0, 25.0, 25.0, 1.5], atol=1e-9)
    # diagonal ray toward the box corner (1.5, 0.25) from (1.0, -0.25): 45 degrees, distance sqrt(0.5)
    ranges = _scan((1.0, -0.25), np.pi / 4, box, rays=1)
    np.testing.assert_allclose(ranges, [np.sqrt(0.5)], atol=1e-9)
    # range cap
    assert _scan((0.0, 0.0), 0.0, [[40.0, 0.0, 1.0, 1.0]], max_range=25.0)[0] == 25.0


def test_line_of_sight():
    boxes = np.array([[[2.0, 0.0, 0.5, 0.5]]])
    targets = np.array([[[4.0, 0.0], [4.0, 3.0], [1.0, 0.0], [3.0, 0.0]]])
    valid = np.array([[True, True, True, False]])
    vis = line_of_sight(np.zeros((1, 2)), targets, valid, boxes, np.array([1]))
    assert vis.tolist() == [[False, True, True, False]]


def test_point_box_distance():
    d = point_box_distance([[0.0, 0.0], [2.0, 0.0], [3.0, 3.0]], [[2.0, 0.0, 0.5, 1.0]])
    np.testing.assert_allclose(d[:, 0], [1.5, -0.5, np.hypot(0.5, 2.0)])


#: Bullet's box shape is a box shrunk by its collision margin and re-grown by it: its vertical edges
#: are rounded with this radius, so rays that hit within it of a box corner differ by design.
BULLET_MARGIN = 0.04


def _near_corner(points, boxes, num, tol):
    """[N, R] bool: the hit point lies within ``tol`` of a corner of one of the env's boxes."""
    out = np.zeros(points.shape[:2], bool)
    for i in range(points.shape[0]):
        b = boxes[i, : num[i]]
        corners = np.concatenate([b[:, :2] + b[:, 2:] * np.array(s) for s in ((1, 1), (1, -1), (-1, 1), (-1, -1))])
        out[i] = np.linalg.norm(points[i][:, None] - corners[None], axis=-1).min(axis=1) < tol
    return out


def test_lidar_matches_pybullet_raytest_on_100_scenes():
    """The analytic caster agrees with rayTestBatch within 1 mm on 100 random scenes.

    Rays that hit within Bullet's collision margin of a box corner (rounded in Bullet, sharp in
    the scenario) are excluded. Bullet's GJK ray test itself places faces up to ~1.6 mm off on
    thin (0.1 m) boxes (measured against exact slab intersection), and a grazing ray multiplies a
    face offset by 1 / cos(incidence). So: 99.9 % of the remaining rays agree within 1 mm in range,
    and every one within 2 mm measured along the surface normal.
    """
    cfg = make_config("more_constrained")
    rng = np.random.default_rng(123)
    num_envs, rounds = 25, 4
    world = World(cfg, num_envs)
    excluded, total, errors, normal_errors = 0, 0, [], []
    try:
        for _ in range(rounds):
            world.reset(range(num_envs), [sample_scenario(rng, cfg) for _ in range(num_envs)])
            world.robot_heading[:] = rng.uniform(-np.pi, np.pi, num_envs)
            ours = world.lidar()
            z = cfg.robot_height / 2
            starts, ends = [], []
            for i in range(num_envs):
                origin = world.robot_position[i] + world.offsets[i]
                angles = world.robot_heading[i] + world.ray_angles
                dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
                for d in dirs:
                    starts.append([origin[0], origin[1], z])
                    ends.append([origin[0] + d[0] * cfg.lidar_range, origin[1] + d[1] * cfg.lidar_range, z])
            hits = p.rayTestBatch(starts, ends, collisionFilterMask=_STATIC, physicsClientId=world.client)
            theirs = np.array([h[2] if h[0] >= 0 else 1.0 for h in hits]).reshape(num_envs, -1) * cfg.lidar_range
            normals = np.array([h[4][:2] for h in hits]).reshape(num_envs, -1, 2)
            angles = world.robot_heading[:, None] + world.ray_angles[None]
            dirs = np.stack([np.cos(angles), np.sin(angles)], -1)
            points = world.robot_position[:, None] + ours[..., None] * dirs
            corner = _near_corner(points, world.boxes, world.num_static, BULLET_MARGIN)
            err = np.abs(theirs - ours)
            errors.append(err[~corner])
            normal_errors.append((err * np.abs((dirs * normals).sum(-1)))[~corner])
            excluded += corner.sum()
            total += corner.size
    finally:
        world.close()
    errors, normal_errors = np.concatenate(errors), np.concatenate(normal_errors)
    assert np.mean(errors < 1e-3) >= 0.999, f"only {np.mean(errors < 1e-3):.4%} of rays within 1 mm"
    assert normal_errors.max() < 2e-3, f"max surface disagreement {normal_errors.max():.2e} m"
    assert excluded / total < 0.1, f"{excluded} of {total} rays hit near a corner: too few compared"


def _random_boxes(rng, count):
    return np.concatenate([rng.uniform(-4, 4, (count, 2)), rng.uniform(0.05, 1.5, (count, 2))], axis=1)


def test_compiled_clearance_tests_match_the_numpy_reference_bit_for_bit():
    """``clear_of_boxes`` / ``boxes_apart`` are the threshold tests of ``point_box_distance`` /
    ``box_gap``, with points on the threshold and inside boxes among the cases."""
    rng = np.random.default_rng(0)
    for _ in range(50):
        boxes = _random_boxes(rng, int(rng.integers(0, 12)))
        points = rng.uniform(-5, 5, (300, 2))
        if len(boxes):  # points exactly on the threshold: a face shifted out by the clearance
            points[:len(boxes), 0] = boxes[:, 0] + boxes[:, 2] + 0.25
            points[:len(boxes), 1] = boxes[:, 1]
            expected = point_box_distance(points, boxes).min(axis=1) >= 0.25
        else:
            expected = np.ones(len(points), bool)
        np.testing.assert_array_equal(clear_of_boxes(points, boxes, 0.25), expected)
        cands = _random_boxes(rng, 100)
        expected = box_gap(cands, boxes).min(axis=1) >= 0.5 if len(boxes) else np.ones(100, bool)
        np.testing.assert_array_equal(boxes_apart(cands, boxes, 0.5), expected)


def test_cast_rays_is_the_per_ray_slab_test_bit_for_bit():
    """The box-major caster gives exactly what one ``_ray_box`` test per ray and box gives."""
    rng = np.random.default_rng(1)
    n, r = 3, 24
    boxes = np.stack([_random_boxes(rng, 6) for _ in range(n)])
    boxes[0, 0] = (0.0, 0.0, 0.5, 0.5)  # an origin inside a box: range 0
    origins = np.stack([np.zeros(2), rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2)])
    headings = np.array([0.0, np.pi / 2, rng.uniform(-np.pi, np.pi)])  # axis-parallel rays too
    angles = np.arange(r) * 2 * np.pi / r
    num = np.array([6, 4, 0])
    ours = cast_rays(origins, headings, angles, boxes, num, 25.0)
    for i in range(n):
        for k in range(r):
            a = headings[i] + angles[k]
            best = 25.0
            for b in range(num[i]):
                best = min(best, _ray_box(origins[i, 0], origins[i, 1], np.cos(a), np.sin(a), *boxes[i, b]))
            assert ours[i, k] == best, (i, k)
    assert (ours[0] == 0.0).all() and (ours[2] == 25.0).all()
