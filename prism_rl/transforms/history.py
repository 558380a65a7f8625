"""``TrajectoryHistory``: the last ``T`` frames of every agent slot in the robot-anchored local frame."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import Binary, Composite, Unbounded

from prism_rl.keys import (
    AGENTS_ID,
    AGENTS_POSITION,
    AGENTS_VALID,
    AGENTS_VELOCITY,
    PRISM_HISTORY,
    PRISM_HISTORY_MASK,
    PRISM_HISTORY_WRITTEN,
)
from prism_rl.transforms._common import StatefulTransform, check_positive, encoder_due, format_key
from prism_rl.transforms._kernels import history_local, history_push

__all__ = ["TrajectoryHistory"]


class TrajectoryHistory(StatefulTransform):
    """Keeps the last ``T`` frames ``[px, py, vx, vy]`` of every agent slot of every env.

    Reads (shapes for an env of batch shape ``*B`` with ``A`` agent slots):

    - ``position_key`` ``[*B, A, 2]`` float: positions in any fixed world frame (metres);
    - ``valid_key`` ``[*B, A]`` bool: the slot holds a present agent;
    - ``velocity_key`` ``[*B, A, 2]`` (optional; ``None``: finite differences
      ``(p_t - p_{t-1}) / dt`` of consecutive valid frames, zero on an agent's first frame);
    - ``id_key`` ``[*B, A]`` int (optional; ``None``: a slot always holds the same agent):
      when a slot's id changes, that slot's history restarts empty;
    - ``heading_key`` (optional): the robot's heading angle (radians, world frame), ``[*B]`` or
      ``[*B, 1]``, or ``[*B, F]`` with ``heading_index`` picking the component.

    Writes ``history_key`` ``[*B, A, T, 4]`` (zero on invalid frames) and ``mask_key``
    ``[*B, A, T]`` bool (True: the frame is valid). Frame ``T - 1`` is the current one.

    Local frame: the origin is the robot's (slot ``robot_index``) position at the window's first
    frame (the oldest frame of the window at which the robot is valid; right after a reset, the
    reset frame) and the x-axis is the robot's velocity direction at that frame. When the robot
    stands still there (speed ``<= min_speed``) the x-axis is its heading, taken from, in order:

    1. the angle read from ``heading_key`` at that frame, when a ``heading_key`` is given;
    2. the direction of the robot's most recent moving velocity before that frame (same episode);
    3. the direction of its earliest moving velocity later in the window (a robot that has not
       moved since the reset, e.g. on the reset frame, where velocities are zero by contract;
       every frame of the window is in the past, so this stays causal);
    4. the world x-axis (the robot has not moved at all since the reset).

    Rules 1-3 make the history invariant to translating and rotating the world. Velocities are
    rotated into the same frame. Without any valid robot frame the world frame is used as is.

    Resets clear only the envs flagged by ``_reset`` (all of them when it is absent) and start
    their history with the reset frame; the other envs' histories are returned unchanged.

    Args:
        T: frames kept (>= 1).
        position_key, velocity_key, valid_key, id_key: input keys by role (see above); the
            defaults match :class:`prism_rl.envs.CrowdNavEnv`.
        robot_index: the slot whose motion defines the local frame.
        dt: seconds between frames (finite-difference velocities only).
        heading_key, heading_index: optional robot heading (see above).
        min_speed: speed (m/s) above which a velocity defines a direction.
        history_key, mask_key: output keys.
        reset_key: the reset entry to read; default: the parent env's reset keys.
        encode_every: ``None`` (default): write ``history_key`` at every step; an int: only at the
            steps where :class:`StyleEncoder`'s schedule with ``every=encode_every`` is due, and
            only those envs' rows (the others zero), marked by ``written_key`` ``[*B]`` bool.
        backend: ``"auto"`` (default): compiled CPU kernels for float32 / float64 CPU state, the
            torch code otherwise; ``"torch"``; ``"numba"`` (the kernels or an error). The outputs
            agree to float rounding (``prism_rl.transforms._common.BACKENDS``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.envs import EnvBase, TransformedEnv
        >>> from torchrl.data import Binary, Composite, Unbounded
        >>> class Walkers(EnvBase):  # 2 envs, 3 agents walking along +y at 1 m/s
        ...     def __init__(self):
        ...         super().__init__(batch_size=[2])
        ...         self.observation_spec = Composite(
        ...             pos=Unbounded((2, 3, 2)), alive=Binary(shape=(2, 3), dtype=torch.bool),
        ...             shape=(2,))
        ...         self.action_spec = Unbounded((2, 1))
        ...         self.reward_spec = Unbounded((2, 1))
        ...     def _reset(self, td):
        ...         self.p = torch.arange(6.0).reshape(2, 3, 1).expand(2, 3, 2).clone()
        ...         return TensorDict(pos=self.p.clone(), alive=torch.ones(2, 3, dtype=torch.bool),
        ...                           batch_size=[2])
        ...     def _step(self, td):
        ...         self.p[..., 1] += 0.1
        ...         return TensorDict(pos=self.p.clone(), alive=torch.ones(2, 3, dtype=torch.bool),
        ...                           reward=torch.zeros(2, 1), done=torch.zeros(2, 1, dtype=torch.bool),
        ...                           batch_size=[2])
        ...     def _set_seed(self, seed):
        ...         pass
        >>> env = TransformedEnv(Walkers(), TrajectoryHistory(
        ...     T=4, position_key="pos", valid_key="alive", velocity_key=None, id_key=None))
        >>> td = env.rollout(3)
        >>> td["next", "prism", "history"].shape        # [env, step, agent, T, 4]
        torch.Size([2, 3, 3, 4, 4])
        >>> td["next", "prism", "history_mask"][0, -1, 0].tolist()   # reset frame + 3 steps
        [True, True, True, True]
        >>> # robot (slot 0) moves along world +y: that is the local +x axis, origin at its start
        >>> td["next", "prism", "history"][0, -1, 0, :, :2].double().round(decimals=3).tolist()
        [[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [0.3, 0.0]]
    """

    _state_names = ("_frames", "_valid", "_heading", "_carry", "_ids", "_steps", "_frame_index",
                    "_orders")
    _float_state = "_frames"

    def __init__(
        self,
        T: int = 30,
        *,
        position_key: NestedKey = AGENTS_POSITION,
        velocity_key: NestedKey | None = AGENTS_VELOCITY,
        valid_key: NestedKey = AGENTS_VALID,
        id_key: NestedKey | None = AGENTS_ID,
        robot_index: int = 0,
        dt: float = 0.1,
        heading_key: NestedKey | None = None,
        heading_index: int | None = None,
        min_speed: float = 1e-3,
        history_key: NestedKey = PRISM_HISTORY,
        mask_key: NestedKey = PRISM_HISTORY_MASK,
        reset_key: NestedKey | None = None,
        encode_every: int | None = None,
        written_key: NestedKey = PRISM_HISTORY_WRITTEN,
        backend: str = "auto",
    ):
        owner = type(self).__name__
        self.T = check_positive(owner, "T", T, integer=True)
        self.encode_every = None if encode_every is None else check_positive(
            owner, "encode_every", encode_every, integer=True)
        self.dt = check_positive(owner, "dt", dt)
        if isinstance(robot_index, bool) or not isinstance(robot_index, int):
            raise ValueError(f"{owner}: robot_index must be an int slot index, got {robot_index!r}")
        self.robot_index = robot_index
        try:
            self.min_speed = float(min_speed)
        except (TypeError, ValueError):
            raise ValueError(f"{owner}: min_speed must be a number >= 0, got {min_speed!r}") from None
        if not self.min_speed >= 0:
            raise ValueError(f"{owner}: min_speed must be a number >= 0, got {min_speed!r}")
        if heading_index is not None and heading_key is None:
            raise ValueError(f"{owner}: heading_index={heading_index!r} needs a heading_key")
        if heading_index is not None and (
            isinstance(heading_index, bool) or not isinstance(heading_index, int)
        ):
            raise ValueError(f"{owner}: heading_index must be an int or None, got {heading_index!r}")
        for name, key in (("position_key", position_key), ("valid_key", valid_key),
                          ("history_key", history_key), ("mask_key", mask_key)):
            if key is None:
                raise ValueError(f"{owner}: {name} is required, got None")
        self.position_key = unravel_key(position_key)
        self.velocity_key = None if velocity_key is None else unravel_key(velocity_key)
        self.valid_key = unravel_key(valid_key)
        self.id_key = None if id_key is None else unravel_key(id_key)
        self.heading_key = None if heading_key is None else unravel_key(heading_key)
        self.heading_index = heading_index
        self.history_key = unravel_key(history_key)
        self.mask_key = unravel_key(mask_key)
        self.written_key = unravel_key(written_key)
        in_keys = [k for k in self._roles().values()]
        out_keys = [self.history_key, self.mask_key]
        if self.encode_every is not None:
            out_keys.append(self.written_key)
        super().__init__(in_keys, out_keys, reset_key, backend)

    def _roles(self) -> dict[str, NestedKey]:
        roles = {"position_key": self.position_key, "valid_key": self.valid_key}
        if self.velocity_key is not None:
            roles["velocity_key"] = self.velocity_key
        if self.id_key is not None:
            roles["id_key"] = self.id_key
        if self.heading_key is not None:
            roles["heading_key"] = self.heading_key
        return roles

    # ------------------------------------------------------------------ inputs
    def _batch_of(self, data: TensorDictBase) -> torch.Size:
        pos = self._get(data, "position_key")
        if pos.ndim < 2 or pos.shape[-1] != 2:
            raise ValueError(
                f"{type(self).__name__}: position_key={format_key(self.position_key)} must have "
                f"shape [*, A, 2], got {list(pos.shape)}"
            )
        return pos.shape[:-2]

    def _slot(self, num_agents: int) -> int:
        if not -num_agents <= self.robot_index < num_agents:
            raise ValueError(
                f"{type(self).__name__}: robot_index={self.robot_index} is out of range for "
                f"{num_agents} agent slots (allowed: {-num_agents}..{num_agents - 1})"
            )
        return self.robot_index % num_agents

    def _read(self, data: TensorDictBase):
        owner = type(self).__name__
        pos = self._get(data, "position_key")
        agents_shape = pos.shape[:-1]
        valid = self._get(data, "valid_key")
        if valid.shape != agents_shape:
            raise ValueError(
                f"{owner}: valid_key={format_key(self.valid_key)} must have shape "
                f"{list(agents_shape)} (position's [*, A]), got {list(valid.shape)}"
            )
        valid = valid.to(torch.bool)
        vel = None
        if self.velocity_key is not None:
            vel = self._get(data, "velocity_key")
            if vel.shape != pos.shape:
                raise ValueError(
                    f"{owner}: velocity_key={format_key(self.velocity_key)} must have shape "
                    f"{list(pos.shape)} (position's [*, A, 2]), got {list(vel.shape)}"
                )
            vel = vel.to(pos.dtype)
        ids = None
        if self.id_key is not None:
            ids = self._get(data, "id_key")
            if ids.shape != agents_shape:
                raise ValueError(
                    f"{owner}: id_key={format_key(self.id_key)} must have shape "
                    f"{list(agents_shape)} (position's [*, A]), got {list(ids.shape)}"
                )
        heading = None
        if self.heading_key is not None:
            heading = self._get(data, "heading_key")
            if self.heading_index is not None:
                heading = heading[..., self.heading_index]
            batch = agents_shape[:-1]
            if heading.shape == batch + (1,):
                heading = heading.squeeze(-1)
            if heading.shape != batch:
                raise ValueError(
                    f"{owner}: heading_key={format_key(self.heading_key)} must give one angle per "
                    f"env, shape {list(batch)} or {list(batch) + [1]} (or [*, F] with "
                    f"heading_index), got {list(heading.shape)}"
                )
            heading = heading.to(pos.dtype)
        return pos, valid, vel, ids, heading

    # ------------------------------------------------------------------- state
    # The window is a ring over the T axis: all envs step together, so one write position
    # ``_head`` (the newest frame's index) serves the whole batch and a step writes one frame in
    # place instead of shifting the window; ``_chronological`` turns ring order back into time
    # order (oldest first) for the outputs. Frames of invalid slots hold stale values: they are
    # masked by ``_valid`` where read. State is never handed out (the outputs are new tensors),
    # so it may be updated in place; in the torch code ``_ids`` holds the env's own id tensor and
    # is only replaced (the kernels copy the ids into their own buffer).
    def _allocate(self, data: TensorDictBase) -> None:
        pos = self._get(data, "position_key")
        *batch, a, _ = pos.shape
        t = self.T
        self._slot(a)
        kw = dict(device=pos.device)
        self._frames = torch.zeros(*batch, a, t, 4, dtype=pos.dtype, **kw)  # world [px, py, vx, vy]
        self._valid = torch.zeros(*batch, a, t, dtype=torch.bool, **kw)
        self._heading = torch.zeros(*batch, t, 2, dtype=pos.dtype, **kw)  # robot axis per frame
        self._carry = torch.zeros(*batch, 2, dtype=pos.dtype, **kw)  # latest known robot axis
        self._ids = torch.full((*batch, a), -1, dtype=torch.int64, **kw)
        self._steps = torch.zeros(batch, dtype=torch.int64, **kw)  # steps since the env's reset
        self._frame_index = torch.arange(t, **kw)
        # _orders[h]: the ring positions in time order (oldest first) when the newest frame is at h
        self._orders = (self._frame_index[None, :] + self._frame_index[:, None] + 1) % t
        self._head = t - 1  # ring position of the newest frame

    def _clear(self, mask: torch.Tensor) -> None:
        # the reset frame is pushed by _update right after; nothing else to do here
        return None

    def _chronological(self, ring: torch.Tensor, dim: int) -> torch.Tensor:
        """``ring`` (frames along ``dim`` in ring order) in time order, oldest first: a new tensor."""
        return ring.index_select(dim, self._orders[self._head])

    def _robot_axis(self, vel, valid, carry, heading, same_robot, r):
        """The robot axis ``[*, 2]`` at the newest frame: the robot's velocity direction when it moves
        (``vel`` ``[*, A, 2]``, ``valid`` ``[*, A]``), else the fallback of the class docstring's rules."""
        v_robot = vel[..., r, :] * valid[..., r, None].to(vel.dtype)
        speed = torch.linalg.vector_norm(v_robot, dim=-1, keepdim=True)
        moving = speed > self.min_speed  # (zero when the robot is invalid)
        if heading is not None:
            fallback = torch.stack((torch.cos(heading), torch.sin(heading)), dim=-1)
        elif same_robot is not None:  # a new robot in the slot inherits no heading
            fallback = carry * same_robot
        else:
            fallback = carry
        return torch.where(moving, v_robot / speed.clamp_min(torch.finfo(speed.dtype).tiny), fallback)

    def _update(self, data: TensorDictBase, reset_mask: torch.Tensor | None) -> TensorDictBase:
        pos, valid, vel, ids, heading = self._read(data)
        a = pos.shape[-2]
        if a != self._frames.shape[-3]:
            raise ValueError(
                f"{type(self).__name__}: position_key={format_key(self.position_key)} has {a} "
                f"agent slots, the history holds {self._frames.shape[-3]}"
            )
        r = self._slot(a)
        if self._kernels():
            return self._update_kernels(data, reset_mask, pos, valid, vel, ids, heading, r)
        if reset_mask is not None:
            self._push_reset_frame(reset_mask, pos, valid, vel, ids, heading, r)
            self._steps.masked_fill_(reset_mask, 0)
        else:
            same_robot = None
            if ids is not None:
                ids = ids.to(torch.int64)
                same_agent = ids == self._ids  # [*B, A]
                if not bool(same_agent.all()):  # a slot whose agent changed starts empty
                    self._valid &= same_agent[..., None]
                    same_robot = same_agent[..., r, None]
                self._ids = ids
            prev, head = self._head, (self._head + 1) % self.T
            if vel is None:
                prev_ok = (self._valid[..., prev] & valid)[..., None]
                vel = ((pos - self._frames[..., prev, :2]) / self.dt) * prev_ok
            axis = self._robot_axis(vel, valid, self._carry, heading, same_robot, r)
            self._head = head
            self._frames[..., head, :2] = pos
            self._frames[..., head, 2:] = vel
            self._valid[..., head] = valid
            self._heading[..., head, :] = axis
            self._carry = axis
            self._steps.add_(1)
        if self.encode_every is None:
            # a new tensor every step (never state): callers may edit it in place
            data.set(self.history_key, self._local(self._frames, self._valid, self._heading, r))
        else:
            rows = encoder_due(self._steps, self.T, self.encode_every)
            if reset_mask is not None:
                rows = rows & reset_mask
            if bool(rows.any()):  # else no history at all this step
                history = self._frames.new_zeros(self._frames.shape[:-1] + (4,))
                history[rows] = self._local(self._frames[rows], self._valid[rows], self._heading[rows], r)
                data.set(self.history_key, history)
                data.set(self.written_key, rows)
        data.set(self.mask_key, self._chronological(self._valid, -1))
        return data

    def _update_kernels(self, data, reset_mask, pos, valid, vel, ids, heading, r) -> TensorDictBase:
        """:meth:`_update` in two compiled passes (:mod:`prism_rl.transforms._kernels`)."""
        st = self._state_numpy()
        n, a, t, _ = st["_frames"].shape
        dtype = self._frames.dtype
        prev = self._head
        if reset_mask is None:
            self._head = (prev + 1) % t
        head = self._head
        f = st["_frames"].dtype
        mask = np.empty((n, a, t), dtype=np.bool_)
        rows = np.empty(n, dtype=np.bool_)
        count = history_push(
            st["_frames"], st["_valid"], st["_heading"], st["_carry"], st["_ids"], st["_steps"],
            self._rows(pos, dtype), self._rows(valid),
            np.zeros((1, 1, 2), f) if vel is None else self._rows(vel, dtype), vel is not None,
            np.zeros((1, 1), np.int64) if ids is None else self._rows(ids, torch.int64), ids is not None,
            np.zeros(1, f) if heading is None else self._rows(heading, dtype), heading is not None,
            np.zeros(n, np.bool_) if reset_mask is None else self._rows(reset_mask), reset_mask is not None,
            prev, head, r, self.dt, self.min_speed, torch.finfo(dtype).tiny,
            0 if self.encode_every is None else self.encode_every, mask, rows)
        if count:
            history = np.zeros((n, a, t, 4), dtype=f)  # pages of rows not written stay untouched
            history_local(st["_frames"], st["_valid"], st["_heading"], rows, head, r, self.min_speed, history)
            data.set(self.history_key, self._output(history))
            if self.encode_every is not None:
                data.set(self.written_key, self._output(rows))
        data.set(self.mask_key, self._output(mask))
        return data

    def _push_reset_frame(self, mask, pos, valid, vel, ids, heading, r) -> None:
        """Envs flagged by ``mask`` restart with the reset frame alone; the others are unchanged."""
        sel = mask
        n = int(sel.sum())
        if n == 0:
            return
        head = self._head
        v = torch.zeros_like(pos[sel]) if vel is None else vel[sel]  # no earlier frame to difference
        h = None if heading is None else heading[sel]
        axis = self._robot_axis(v, valid[sel], self._carry.new_zeros(n, 2), h, None, r)
        frames = self._frames[sel]
        frames[..., head, :2] = pos[sel]
        frames[..., head, 2:] = v
        valid_sel = torch.zeros((n,) + self._valid.shape[-2:], dtype=torch.bool, device=pos.device)
        valid_sel[..., head] = valid[sel]
        heading_sel = torch.zeros((n,) + self._heading.shape[-2:], dtype=pos.dtype, device=pos.device)
        heading_sel[..., head, :] = axis
        self._frames[sel] = frames
        self._valid[sel] = valid_sel
        self._heading[sel] = heading_sel
        self._carry[sel] = axis
        if ids is not None:
            state = self._ids.clone()  # may be the env's own tensor: replaced, not edited
            state[sel] = ids.to(torch.int64)[sel]
            self._ids = state

    def _local(self, frames, valid, heading, r: int) -> torch.Tensor:
        """``frames`` ``[*, A, T, 4]`` (world ``[px, py, vx, vy]``), ``valid`` ``[*, A, T]`` and
        ``heading`` ``[*, T, 2]``, all in ring order -> the local-frame history ``[*, A, T, 4]`` in
        time order, zero on invalid frames."""
        frames = self._chronological(frames, -2)
        valid = self._chronological(valid, -1)
        heading = self._chronological(heading, -2)
        t = frames.shape[-2]
        robot_valid = valid[..., r, :]  # [*, T]
        first = robot_valid.to(torch.int8).argmax(-1, keepdim=True)  # first valid frame (0: none)
        has_robot = robot_valid.any(-1, keepdim=True)  # [*, 1]
        robot = frames[..., r, :, :]  # [*, T, 4]
        at_first = robot.gather(-2, first[..., None].expand(*first.shape, 4)).squeeze(-2)
        origin = at_first[..., :2] * has_robot
        # 1. the axis stored for the first frame: its velocity direction, else heading_key / the
        #    latest earlier moving direction (0 when unknown)
        axis = heading.gather(-2, first[..., None].expand(*first.shape, 2)).squeeze(-2)
        known = (axis != 0).any(-1, keepdim=True) & has_robot
        if not bool(known.all()):
            # 2. the earliest moving velocity later in the window, 3. the world x-axis
            speed = torch.linalg.vector_norm(robot[..., 2:], dim=-1)
            later = (speed > self.min_speed) & robot_valid & (self._frame_index[:t] >= first)
            j = later.to(torch.int8).argmax(-1, keepdim=True)[..., None].expand(*first.shape, 2)
            later_axis = robot[..., 2:].gather(-2, j).squeeze(-2)
            unit_x = torch.zeros_like(axis)
            unit_x[..., 0] = 1.0
            fallback = torch.where(later.any(-1, keepdim=True), later_axis, unit_x)
            axis = torch.where(known, axis, fallback)
        axis = axis / torch.linalg.vector_norm(axis, dim=-1, keepdim=True)
        # as complex numbers, position p and velocity v of a frame map to (p - origin) * conj(axis)
        # and v * conj(axis) (a rotation by -angle(axis)); invalid frames to 0
        work = frames.dtype if frames.dtype in (torch.float32, torch.float64) else torch.float32
        pv = torch.view_as_complex(frames.to(work).reshape(*frames.shape[:-1], 2, 2))  # [*, A, T, 2]
        shift = torch.cat((origin, torch.zeros_like(origin)), -1).to(work).reshape(*origin.shape[:-1], 2, 2)
        shift = torch.view_as_complex(shift)[..., None, None, :]  # [*, 1, 1, 2]: (origin, 0)
        scale = torch.view_as_complex(axis.to(work).contiguous()).conj()[..., None, None] * valid  # [*, A, T]
        local = torch.view_as_real((pv - shift) * scale[..., None])  # [*, A, T, 2, 2]
        return local.reshape(frames.shape).to(frames.dtype)

    # ------------------------------------------------------------------- specs
    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        owner = type(self).__name__
        self._check_reset_key()
        pos_spec = self._observation_leaf(observation_spec, "position_key")
        shape = pos_spec.shape
        if len(shape) < 2 or shape[-1] != 2:
            raise ValueError(
                f"{owner}: position_key={format_key(self.position_key)} must have shape "
                f"[*, A, 2] in the observation spec, got {list(shape)}"
            )
        agents = shape[:-1]
        self._slot(shape[-2])
        expected = {"valid_key": agents, "velocity_key": shape, "id_key": agents}
        for role, want in expected.items():
            if role not in self._roles():
                continue
            got = self._observation_leaf(observation_spec, role).shape
            if got != want:
                raise ValueError(
                    f"{owner}: {role}={format_key(self._roles()[role])} must have shape "
                    f"{list(want)} in the observation spec (position's "
                    f"{'[*, A, 2]' if role == 'velocity_key' else '[*, A]'}), got {list(got)}"
                )
        if self.heading_key is not None:
            heading_spec = self._observation_leaf(observation_spec, "heading_key")
            batch = tuple(agents[:-1])
            features = tuple(heading_spec.shape[len(batch):])
            if self.heading_index is not None:
                width = features[-1] if features else 0
                if not -width <= self.heading_index < width:
                    raise ValueError(
                        f"{owner}: heading_index={self.heading_index} out of range for "
                        f"heading_key={format_key(self.heading_key)} of shape {list(heading_spec.shape)} in the "
                        f"observation spec (allowed: {-width} to {width - 1})" if width else
                        f"{owner}: heading_index={self.heading_index} given but heading_key="
                        f"{format_key(self.heading_key)} has no feature dimension (shape "
                        f"{list(heading_spec.shape)}); drop heading_index")
        observation_spec[self.history_key] = Unbounded(
            shape=agents + (self.T, 4), dtype=pos_spec.dtype, device=pos_spec.device
        )
        observation_spec[self.mask_key] = Binary(
            shape=agents + (self.T,), dtype=torch.bool, device=pos_spec.device
        )
        if self.encode_every is not None:
            observation_spec[self.written_key] = Binary(
                shape=agents[:-1], dtype=torch.bool, device=pos_spec.device
            )
        return observation_spec

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(T={self.T}, position_key={self.position_key}, "
            f"velocity_key={self.velocity_key}, valid_key={self.valid_key}, id_key={self.id_key}, "
            f"robot_index={self.robot_index}, dt={self.dt})"
        )
