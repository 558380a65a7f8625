"""Small TorchRL envs (not CrowdNavEnv) and a scripted encoder for the transform tests.

``LineCrowdEnv``: a natively batched env (any batch shape) whose agents walk on straight lines,
with configurable key names, optional velocity / id keys, per-env episode lengths (so partial
resets happen), padded slots and periodic slot re-use (a slot gets a new agent and a new id).

``ScriptedEnv``: plays back given per-frame positions / validity / ids (frame 0 is the reset frame),
so a test controls every frame exactly.

``ScriptedEncoder``: an ``nn.Module`` with the PrismEncoder call signature that logs its calls and
returns ``value * ones`` (``value`` = the number of calls so far, starting at 1, or a preset list).
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.data import Binary, Composite, Unbounded
from torchrl.envs import EnvBase

from prism_rl.keys import AGENTS_ID, AGENTS_POSITION, AGENTS_VALID, AGENTS_VELOCITY


def _reset_mask(td: TensorDictBase | None, batch_size: torch.Size) -> torch.Tensor:
    if td is None or td.get("_reset", None) is None:
        return torch.ones(batch_size, dtype=torch.bool)
    r = td.get("_reset")
    return r.reshape(*batch_size, -1).any(-1)


class LineCrowdEnv(EnvBase):
    """Agents moving at constant velocity from random starts; robot in ``robot_index``.

    Args:
        batch_size: any shape (``()`` for an unbatched env).
        num_agents: agent slots ``A``.
        num_valid: slots ``< num_valid`` hold an agent, the rest are padding (``valid`` False,
            ``id`` -1, position 0).
        episode_len: steps per episode: an int, or a tensor of shape ``batch_size``.
        respawn_every: every that many steps the last valid slot gets a new agent (new id, new
            start) -- slot re-use within an episode. ``None``: never.
        position_key, velocity_key, valid_key, id_key: key names; ``None`` omits that key.
        speed: m/s of every agent.
    """

    def __init__(
        self,
        batch_size=(4,),
        num_agents: int = 5,
        num_valid: int | None = None,
        *,
        episode_len=40,
        respawn_every: int | None = None,
        position_key=AGENTS_POSITION,
        velocity_key=AGENTS_VELOCITY,
        valid_key=AGENTS_VALID,
        id_key=AGENTS_ID,
        heading_key=None,
        speed: float = 0.5,
        dt: float = 0.1,
        seed: int = 0,
    ):
        super().__init__(batch_size=torch.Size(batch_size))
        b = self.batch_size
        self.num_agents = num_agents
        self.num_valid = num_agents if num_valid is None else num_valid
        self.episode_len = torch.as_tensor(episode_len).expand(b).clone()
        self.respawn_every = respawn_every
        self.keys = dict(position=position_key, velocity=velocity_key, valid=valid_key, id=id_key,
                         heading=heading_key)
        self.speed = speed
        self.dt = dt
        obs = {}
        obs[position_key] = Unbounded(shape=b + (num_agents, 2))
        if velocity_key is not None:
            obs[velocity_key] = Unbounded(shape=b + (num_agents, 2))
        obs[valid_key] = Binary(shape=b + (num_agents,), dtype=torch.bool)
        if id_key is not None:
            obs[id_key] = Unbounded(shape=b + (num_agents,), dtype=torch.int64)
        if heading_key is not None:
            obs[heading_key] = Unbounded(shape=b + (1,))
        spec = Composite(shape=b)
        for key, leaf in obs.items():
            spec[key] = leaf
        self.observation_spec = spec
        self.action_spec = Unbounded(shape=b + (1,))
        self.reward_spec = Unbounded(shape=b + (1,))
        self._gen = torch.Generator().manual_seed(seed)
        self._next_id = 0
        self._t = torch.zeros(b, dtype=torch.int64)
        self._start = torch.zeros(b + (num_agents, 2))
        self._vel = torch.zeros(b + (num_agents, 2))
        self._age = torch.zeros(b + (num_agents,), dtype=torch.int64)
        self._ids = torch.full(b + (num_agents,), -1, dtype=torch.int64)
        self._valid = torch.zeros(b + (num_agents,), dtype=torch.bool)
        self._valid[..., : self.num_valid] = True

    def _set_seed(self, seed: int | None) -> None:
        self._gen.manual_seed(0 if seed is None else seed)

    def _spawn(self, mask: torch.Tensor) -> None:
        """New agents (start, direction, id) in the slots flagged by ``mask`` ``[*B, A]``."""
        n = int(mask.sum())
        if n == 0:
            return
        start = (torch.rand(n, 2, generator=self._gen) - 0.5) * 6.0
        angle = torch.rand(n, generator=self._gen) * 2 * math.pi
        vel = torch.stack((angle.cos(), angle.sin()), -1) * self.speed
        self._start[mask] = start
        self._vel[mask] = vel
        self._age[mask] = 0
        self._ids[mask] = torch.arange(self._next_id, self._next_id + n)
        self._next_id += n
        self._ids[~self._valid] = -1

    def _obs(self) -> TensorDict:
        v = self._valid[..., None].float()
        pos = (self._start + self._vel * (self._age[..., None] * self.dt)) * v
        td = TensorDict(batch_size=self.batch_size)
        td.set(self.keys["position"], pos)
        if self.keys["velocity"] is not None:
            td.set(self.keys["velocity"], self._vel * v)
        td.set(self.keys["valid"], self._valid.clone())
        if self.keys["id"] is not None:
            td.set(self.keys["id"], self._ids.clone())
        if self.keys["heading"] is not None:
            robot_vel = self._vel[..., 0, :]
            td.set(self.keys["heading"], torch.atan2(robot_vel[..., 1], robot_vel[..., 0])[..., None])
        return td

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = _reset_mask(tensordict, self.batch_size)
        self._t[mask] = 0
        self._spawn(mask[..., None] & self._valid)
        return self._obs()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._t += 1
        self._age += 1
        if self.respawn_every is not None:
            due = (self._t % self.respawn_every == 0)[..., None]
            slot = torch.zeros_like(self._valid)
            slot[..., self.num_valid - 1] = True
            self._spawn(due & slot & self._valid)
        td = self._obs()
        done = (self._t >= self.episode_len)[..., None]
        td.set("reward", torch.zeros(self.batch_size + (1,)))
        td.set("done", done)
        td.set("terminated", done.clone())
        return td


class ScriptedEnv(EnvBase):
    """Plays back ``positions`` ``[S, *B, A, 2]`` (frame 0 at reset, frame k after step k).

    ``valid`` ``[S, *B, A]`` and ``ids`` ``[S, *B, A]`` are optional (all valid; no id key);
    ``extras`` maps more observation keys to ``[S, *B, ...]`` float tensors.
    A reset restarts the flagged envs at frame 0. ``done`` is always False; past the last frame
    the last frame repeats.
    """

    def __init__(self, positions: torch.Tensor, valid: torch.Tensor | None = None,
                 ids: torch.Tensor | None = None, *, extras: dict | None = None,
                 position_key=AGENTS_POSITION, valid_key=AGENTS_VALID, id_key=AGENTS_ID):
        batch = positions.shape[1:-2]
        super().__init__(batch_size=batch)
        self.positions = positions.float()
        self.valid = torch.ones(positions.shape[:-1], dtype=torch.bool) if valid is None else valid
        self.ids = ids
        self.keys = dict(position=position_key, valid=valid_key, id=id_key if ids is not None else None)
        a = positions.shape[-2]
        spec = Composite(shape=batch)
        spec[position_key] = Unbounded(shape=batch + (a, 2))
        spec[valid_key] = Binary(shape=batch + (a,), dtype=torch.bool)
        if ids is not None:
            spec[id_key] = Unbounded(shape=batch + (a,), dtype=torch.int64)
        self.extras = {k: v.float() for k, v in (extras or {}).items()}
        for key, value in self.extras.items():
            spec[key] = Unbounded(shape=value.shape[1:])
        self.observation_spec = spec
        self.action_spec = Unbounded(shape=batch + (1,))
        self.reward_spec = Unbounded(shape=batch + (1,))
        self._frame = torch.zeros(batch, dtype=torch.int64)

    def _set_seed(self, seed):
        pass

    def _obs(self) -> TensorDict:
        f = self._frame.clamp_max(self.positions.shape[0] - 1)
        def pick(x):
            idx = f.reshape(1, *f.shape, *([1] * (x.ndim - 1 - f.ndim)))
            idx = idx.expand(1, *x.shape[1:])
            return x.gather(0, idx).squeeze(0)
        td = TensorDict(batch_size=self.batch_size)
        td.set(self.keys["position"], pick(self.positions))
        td.set(self.keys["valid"], pick(self.valid))
        if self.ids is not None:
            td.set(self.keys["id"], pick(self.ids))
        for key, value in self.extras.items():
            td.set(key, pick(value))
        return td

    def _reset(self, tensordict=None, **kwargs):
        mask = _reset_mask(tensordict, self.batch_size)
        self._frame[mask] = 0
        return self._obs()

    def _step(self, tensordict):
        self._frame += 1
        td = self._obs()
        td.set("reward", torch.zeros(self.batch_size + (1,)))
        td.set("done", torch.zeros(self.batch_size + (1,), dtype=torch.bool))
        td.set("terminated", torch.zeros(self.batch_size + (1,), dtype=torch.bool))
        return td


class ScriptedEncoder(nn.Module):
    """Encoder stand-in: call ``k`` (1-based) returns ``values[k - 1] * ones(out_dim)`` per slot.

    With ``values=None`` call ``k`` returns ``k``. Records the ``(history, mask)`` it saw.
    """

    def __init__(self, out_dim: int = 3, values=None, T: int | None = None):
        super().__init__()
        self.out_dim = out_dim
        if T is not None:
            self.T = T
        self.values = values
        self.calls: list[tuple[torch.Tensor, torch.Tensor]] = []
        self.modes: list[bool] = []
        self.grad_enabled: list[bool] = []

    def forward(self, history: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        self.calls.append((history.clone(), mask.clone()))
        self.modes.append(self.training)
        self.grad_enabled.append(torch.is_grad_enabled())
        k = len(self.calls)
        value = float(k if self.values is None else self.values[k - 1])
        return torch.full((*history.shape[:-2], self.out_dim), value)
