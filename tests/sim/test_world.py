"""World's PyBullet scene: lazily synchronised human bodies and one multi-link body of boxes per env."""

import numpy as np
import pybullet as p

from prism_rl.sim import World, make_config, sample_scenario


def test_lazy_body_sync_gives_the_contacts_of_a_full_sync():
    """Only human bodies near a robot are moved each step; the robot contacts equal those of a
    scene whose every body is at its true pose, step by step, collisions included."""
    cfg = make_config("more_crowded")
    n = 12
    world = World(cfg, n)
    rng = np.random.default_rng(4)
    gen = np.random.default_rng(5)
    try:
        world.reset(range(n), [sample_scenario(rng, cfg) for _ in range(n)])
        hits = 0
        for _ in range(150):
            world.step(gen.integers(0, 9, n))
            lazy = world.robot_contacts(range(n))
            stale = (world._human_body_xy != world.crowd.position).any(-1) & world.crowd.present
            world._sync_bodies(range(n), everything=True)
            full = world.robot_contacts(range(n))
            for kind in lazy:
                np.testing.assert_array_equal(lazy[kind], full[kind])
            hits += int(full["collision_human"].sum())
            assert stale.any(), "the lazy sync should leave far bodies where they were"
            done = np.flatnonzero(world.outcome["collision_human"] | world.outcome["collision_obstacle"])
            if len(done):
                world.reset(done, [sample_scenario(rng, cfg) for _ in done])
        assert hits > 0, "the rollout must include human contacts"
    finally:
        world.close()


def test_each_env_holds_its_boxes_as_links_of_one_body():
    cfg = make_config("train")
    world = World(cfg, 2)
    rng = np.random.default_rng(0)
    try:
        for _ in range(2):  # the second reset replaces the first episode's body
            scenarios = [sample_scenario(rng, cfg) for _ in range(2)]
            world.reset([0, 1], scenarios)
        for i, sc in enumerate(scenarios):
            (body,) = world.box_bodies[i]
            assert p.getNumJoints(body, physicsClientId=world.client) == sc.num_boxes
            for link, (cx, cy, hw, hh) in enumerate(sc.boxes):
                lo, hi = p.getAABB(body, link, physicsClientId=world.client)
                centre = (np.asarray(lo[:2]) + np.asarray(hi[:2])) / 2 - world.offsets[i]
                np.testing.assert_allclose(centre, (cx, cy), atol=1e-6)
                np.testing.assert_allclose((np.asarray(hi[:2]) - np.asarray(lo[:2])) / 2, (hw, hh), atol=0.05)
        assert p.getNumBodies(physicsClientId=world.client) == len(world.body_kind) + 2 * 2  # + robots and goals
    finally:
        world.close()
