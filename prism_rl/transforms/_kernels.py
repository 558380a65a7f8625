"""Compiled CPU kernels of the PRISM transforms' per-step bookkeeping (numba).

Each kernel does, in one pass over the batch, what the torch code of one transform does in a few
dozen small tensor ops (whose per-op dispatch, not their arithmetic, is what costs on a CPU); the
torch code stays the reference and runs on other devices or with ``backend="torch"``
(``tests/transforms/test_backends.py`` checks that both give the same outputs). Shapes use a flat
batch ``N`` (the transforms reshape ``*B`` to it); kernels update the state arrays in place.
Semantics are documented once, on the transform classes; comments here name the rule each loop
implements.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _ring(head, j, t):
    """Ring position of the ``j``-th frame in time order (0: oldest) when the newest is at ``head``
    (``0 <= j, head < t``: no modulo needed)."""
    k = head + 1 + j
    return k - t if k >= t else k


@numba.njit(cache=True, inline="always")
def _due(steps, t, every):
    """:func:`prism_rl.transforms._common.encoder_due` for one env."""
    return steps >= t - 1 and (steps - (t - 1)) % every == 0


@numba.njit(cache=True)
def history_push(frames, valid, heading, carry, ids_state, steps, pos, valid_in, vel, has_vel, ids,
                 has_ids, angle, has_angle, reset, is_reset, prev, head, r, dt, min_speed, tiny,
                 encode_every, mask_out, rows_out):
    """:class:`TrajectoryHistory`'s update: push the newest frame (a step: every env, at ring position
    ``head``; a reset call: the envs flagged by ``reset`` restart with the reset frame alone), then
    write the history mask in time order and the rows whose local history is due.

    State: ``frames`` ``[N, A, T, 4]`` world ``[px, py, vx, vy]``, ``valid`` ``[N, A, T]``,
    ``heading`` ``[N, T, 2]`` robot axis per frame, ``carry`` ``[N, 2]`` latest robot axis,
    ``ids_state`` ``[N, A]``, ``steps`` ``[N]`` steps since each env's reset. Inputs: ``pos`` /
    ``vel`` ``[N, A, 2]``, ``valid_in`` / ``ids`` ``[N, A]``, ``angle`` ``[N]`` (each with its
    ``has_*`` flag; absent ones are dummies), ``reset`` ``[N]``. Outputs: ``mask_out`` ``[N, A, T]``,
    ``rows_out`` ``[N]`` (every row when ``encode_every < 1``). Returns the number of rows.
    """
    n_env, n_agents, t, _ = frames.shape
    rows = 0
    for n in range(n_env):
        if not is_reset or reset[n]:
            same_robot = True
            vrx = 0.0
            vry = 0.0
            for a in range(n_agents):
                if is_reset:  # the reset frame alone: no earlier frame, no inherited axis
                    for j in range(t):
                        valid[n, a, j] = False
                    if has_ids:
                        ids_state[n, a] = ids[n, a]
                elif has_ids:
                    if ids[n, a] != ids_state[n, a]:  # a new agent in the slot starts empty
                        for j in range(t):
                            valid[n, a, j] = False
                        if a == r:
                            same_robot = False
                    ids_state[n, a] = ids[n, a]
                if has_vel:
                    vx = vel[n, a, 0]
                    vy = vel[n, a, 1]
                elif not is_reset and valid[n, a, prev] and valid_in[n, a]:  # finite differences
                    vx = (pos[n, a, 0] - frames[n, a, prev, 0]) / dt
                    vy = (pos[n, a, 1] - frames[n, a, prev, 1]) / dt
                else:
                    vx = 0.0
                    vy = 0.0
                frames[n, a, head, 0] = pos[n, a, 0]
                frames[n, a, head, 1] = pos[n, a, 1]
                frames[n, a, head, 2] = vx
                frames[n, a, head, 3] = vy
                valid[n, a, head] = valid_in[n, a]
                if a == r and valid_in[n, a]:
                    vrx = vx
                    vry = vy
            # the robot axis at the newest frame: its velocity direction, else the fallback
            speed = math.sqrt(vrx * vrx + vry * vry)
            if speed > min_speed:
                s = max(speed, tiny)
                ax = vrx / s
                ay = vry / s
            elif has_angle:
                ax = math.cos(angle[n])
                ay = math.sin(angle[n])
            elif is_reset or not same_robot:
                ax = 0.0
                ay = 0.0
            else:
                ax = carry[n, 0]
                ay = carry[n, 1]
            if is_reset:
                for j in range(t):
                    heading[n, j, 0] = 0.0
                    heading[n, j, 1] = 0.0
                steps[n] = 0
            else:
                steps[n] += 1
            heading[n, head, 0] = ax
            heading[n, head, 1] = ay
            carry[n, 0] = ax
            carry[n, 1] = ay
        for a in range(n_agents):
            for j in range(t):
                mask_out[n, a, j] = valid[n, a, _ring(head, j, t)]
        row = encode_every < 1 or (_due(steps[n], t, encode_every) and (not is_reset or reset[n]))
        rows_out[n] = row
        rows += row
    return rows


@numba.njit(cache=True)
def history_local(frames, valid, heading, rows, head, r, min_speed, out):
    """The local-frame history ``out`` ``[N, A, T, 4]`` (time order; zero-filled by the caller) of the
    rows flagged by ``rows`` ``[N]``: origin and axis from the robot's oldest valid frame of the
    window, rules 1-4 of :class:`TrajectoryHistory`'s docstring; invalid frames stay 0."""
    n_env, n_agents, t, _ = frames.shape
    for n in range(n_env):
        if not rows[n]:
            continue
        first = 0
        has_robot = False
        for j in range(t):
            if valid[n, r, _ring(head, j, t)]:
                first = j
                has_robot = True
                break
        ox = 0.0
        oy = 0.0
        ax = 0.0
        ay = 0.0
        k = _ring(head, first, t)
        if has_robot:
            ox = frames[n, r, k, 0]
            oy = frames[n, r, k, 1]
            ax = heading[n, k, 0]  # 1. the axis stored for the first frame
            ay = heading[n, k, 1]
        if ax == 0.0 and ay == 0.0:
            ax = 1.0  # 3. the world x-axis ...
            ay = 0.0
            if has_robot:  # 2. ... unless the robot moves later in the window
                for j in range(first, t):
                    k = _ring(head, j, t)
                    vx = frames[n, r, k, 2]
                    vy = frames[n, r, k, 3]
                    if valid[n, r, k] and math.sqrt(vx * vx + vy * vy) > min_speed:
                        ax = vx
                        ay = vy
                        break
        norm = math.sqrt(ax * ax + ay * ay)
        c = ax / norm
        s = ay / norm
        for a in range(n_agents):
            for j in range(t):
                k = _ring(head, j, t)
                if valid[n, a, k]:
                    x = frames[n, a, k, 0] - ox
                    y = frames[n, a, k, 1] - oy
                    vx = frames[n, a, k, 2]
                    vy = frames[n, a, k, 3]
                    out[n, a, j, 0] = x * c + y * s
                    out[n, a, j, 1] = y * c - x * s
                    out[n, a, j, 2] = vx * c + vy * s
                    out[n, a, j, 3] = vy * c - vx * s


@numba.njit(cache=True, inline="always")
def _full(mask, n, a):
    """The slot's history holds ``T`` valid frames."""
    for j in range(mask.shape[2]):
        if not mask[n, a, j]:
            return False
    return True


@numba.njit(cache=True)
def style_schedule(steps, has, z_raw, mask, reset, is_reset, every, due_out):
    """:class:`StyleEncoder`'s schedule: advance ``steps`` ``[N]`` (a reset call: restart the reset
    envs at step 0 with no held estimate, leave the others), write the envs due for an encoder run to ``due_out`` ``[N]`` and drop the held estimates
    (``z_raw`` ``[N, A, D]``, ``has`` ``[N, A]``) of targets whose history ``mask`` ``[N, A, T]``
    lost its full window. Returns the number of due envs."""
    n_env, n_agents, t = mask.shape
    due = 0
    for n in range(n_env):
        if is_reset and reset[n]:  # the episode restarts: its reset frame is step 0
            steps[n] = 0
            for a in range(n_agents):
                has[n, a] = False
                for k in range(z_raw.shape[2]):
                    z_raw[n, a, k] = 0.0
        elif not is_reset:
            steps[n] += 1
        d = _due(steps[n], t, every) and (not is_reset or reset[n])
        due_out[n] = d
        due += d
        for a in range(n_agents):
            if has[n, a] and not _full(mask, n, a):
                has[n, a] = False
                for k in range(z_raw.shape[2]):
                    z_raw[n, a, k] = 0.0
    return due


@numba.njit(cache=True)
def style_fresh(history, mask, due, robot, radius, fresh_out):
    """The targets of the due envs that take a new estimate (``fresh_out`` ``[N, A]``, False
    elsewhere): a full window and another agent valid now within ``radius`` at the current frame
    (``history`` ``[N, A, T, 4]``; ``robot`` < 0: no slot is excluded). Returns how many."""
    n_env, n_agents, t = mask.shape
    last = t - 1
    fresh = 0
    for n in range(n_env):
        for a in range(n_agents):
            fresh_out[n, a] = False
        if not due[n]:
            continue
        for a in range(n_agents):
            if a == robot or not _full(mask, n, a):
                continue
            for b in range(n_agents):
                if b != a and mask[n, b, last]:
                    dx = history[n, a, last, 0] - history[n, b, last, 0]
                    dy = history[n, a, last, 1] - history[n, b, last, 1]
                    if math.sqrt(dx * dx + dy * dy) <= radius:
                        fresh_out[n, a] = True
                        fresh += 1
                        break
    return fresh


@numba.njit(cache=True)
def style_store(z_raw, has, fresh, run, estimate):
    """Store the encoder's ``estimate`` ``[M, A, D]`` of the ``M`` envs flagged by ``run`` ``[N]``
    (in order) for their fresh targets (``fresh`` ``[N, A]``)."""
    m = 0
    for n in range(z_raw.shape[0]):
        if not run[n]:
            continue
        for a in range(z_raw.shape[1]):
            if fresh[n, a]:
                has[n, a] = True
                for k in range(z_raw.shape[2]):
                    z_raw[n, a, k] = estimate[m, a, k]
        m += 1


@numba.njit(cache=True)
def confidence_step(z, sigma2, alpha, seen, z_raw, fresh, mask, has_mask, reset, is_reset, beta,
                    two_gamma2):
    """:class:`StyleConfidence`'s update: restart the targets of reset envs (a reset call) and those
    whose window is no longer full (with ``has_mask``), then the EWMA and RBF confidence of each fresh target (a reset call: only the
    reset envs' targets). State ``z`` ``[N, A, D]``, ``sigma2`` / ``alpha`` / ``seen`` ``[N, A]``;
    inputs ``z_raw`` ``[N, A, D]``, ``fresh`` ``[N, A]``, ``mask`` ``[N, A, T]``, ``reset`` ``[N]``."""
    n_env, n_agents, dim = z.shape
    for n in range(n_env):
        for a in range(n_agents):
            if (is_reset and reset[n]) or (has_mask and seen[n, a] and not _full(mask, n, a)):
                seen[n, a] = False
                sigma2[n, a] = 0.0
                alpha[n, a] = 0.0
                for k in range(dim):
                    z[n, a, k] = 0.0
            if fresh[n, a] and (not is_reset or reset[n]):
                d2 = 0.0
                for k in range(dim):
                    d = z_raw[n, a, k] - z[n, a, k]
                    d2 += d * d
                    z[n, a, k] = (1.0 - beta) * z[n, a, k] + beta * z_raw[n, a, k]
                s2 = (1.0 - beta) * sigma2[n, a] + beta * d2
                sigma2[n, a] = s2
                alpha[n, a] = np.exp(-s2 / two_gamma2)
                seen[n, a] = True
