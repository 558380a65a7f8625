"""The robot's unicycle step and the reward terms: one home for :meth:`prism_rl.sim.World.step` and
the headroom planner (:mod:`prism_rl.headroom.planner`), which scores candidate plans with the
env's own terms.

All functions are elementwise over arrays of any matching shape (``[N]`` envs, ``[C, H]``
candidates x horizon steps) and take the values of :class:`~prism_rl.sim.SimConfig`.
"""

from __future__ import annotations

import numpy as np

from prism_rl.sim.config import SimConfig

__all__ = ["unicycle_speeds", "unicycle_move", "potential_reward", "step_reward"]


def unicycle_speeds(cfg: SimConfig, v, w, action, discrete: bool | None = None):
    """``(v, omega)`` after ``action``: a discrete index ``i`` adds ``(action_dv[i // 3], action_dw[i % 3])``;
    a continuous action ``[..., 2]`` sets them; both clipped to ``[-v_max, v_max]`` / ``[-w_max, w_max]``.
    ``discrete``: which kind ``action`` is (None: ``cfg.action_space``'s)."""
    action = np.asarray(action)
    if cfg.action_space == "discrete" if discrete is None else discrete:
        v = v + np.asarray(cfg.action_dv)[action // 3]
        w = w + np.asarray(cfg.action_dw)[action % 3]
    else:
        v, w = action[..., 0], action[..., 1]
    return np.clip(v, -cfg.v_max, cfg.v_max), np.clip(w, -cfg.w_max, cfg.w_max)


def unicycle_move(cfg: SimConfig, position, heading, v, w):
    """One ``dt`` of motion: the robot turns by ``omega dt`` first, then moves at ``v`` along the new heading.

    Returns:
        ``theta`` (the heading during the step, not wrapped), ``velocity`` ``[..., 2]`` (world frame),
        the new ``position`` ``[..., 2]`` and the new heading wrapped to ``[-pi, pi)``.
    """
    theta = heading + w * cfg.dt
    velocity = v[..., None] * np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    return theta, velocity, position + velocity * cfg.dt, (theta + np.pi) % (2 * np.pi) - np.pi


def potential_reward(cfg: SimConfig, before, after):
    """The progress term: ``potential_factor x`` the decrease of the distance-to-go, clipped to
    ``+-potential_clip``."""
    return np.clip(cfg.potential_factor * (before - after), -cfg.potential_clip, cfg.potential_clip)


def step_reward(cfg: SimConfig, *, progress, d_min, v, w, collision, success, timeout=None):
    """HEIGHT's step reward, checked in its order: timeout, collision, goal, danger (surface distance
    ``d_min`` under ``discomfort_dist``: a penalty growing as it shrinks), else ``progress``; minus the
    spin penalty (``spin_penalty omega^2``, capped), the backward penalty and the time penalty.

    ``timeout``: None for none (the planner's horizon has no time limit).
    """
    collision, success = np.asarray(collision, bool), np.asarray(success, bool)
    timeout = np.zeros_like(collision) if timeout is None else np.asarray(timeout, bool)
    danger = (d_min < cfg.discomfort_dist) & ~timeout & ~collision & ~success
    shape = np.shape(progress)
    reward = np.select(
        [timeout, collision, success, danger],
        [np.full(shape, cfg.reward_timeout), np.full(shape, cfg.reward_collision), np.full(shape, cfg.reward_goal),
         (d_min - cfg.discomfort_dist) * cfg.discomfort_factor * cfg.dt],
        progress,
    )
    reward = reward - np.minimum(cfg.spin_penalty * w**2, cfg.spin_penalty_cap)
    reward = reward - np.where(v < 0, cfg.back_penalty * np.abs(v), 0.0)
    return reward - cfg.time_penalty
