"""Stepping helpers for the transform tests."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict
from torchrl.envs.utils import step_mdp


def run(env, steps: int) -> list[TensorDict]:
    """Reset, then ``steps`` random steps; returns the reset output and every step's next obs."""
    td = env.reset()
    frames = [td.clone()]
    for _ in range(steps):
        td = env.rand_step(td)
        td = step_mdp(td)
        frames.append(td.clone())
    return frames


def partial_reset(env, td: TensorDict, mask) -> TensorDict:
    """``env.reset`` of the envs flagged by ``mask`` (shape: the env's batch shape)."""
    mask = torch.as_tensor(mask, dtype=torch.bool)
    reset_td = td.clone()
    reset_td.set("_reset", mask[..., None])
    return env.reset(reset_td)


def rotation(angle: float) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[c, -s], [s, c]])


def walk(steps: int, batch: tuple, agents: int, seed: int = 0, robot_still: int = 0) -> torch.Tensor:
    """Random smooth trajectories ``[steps + 1, *batch, agents, 2]``; the robot (slot 0) waits
    ``robot_still`` steps before it moves."""
    g = torch.Generator().manual_seed(seed)
    start = (torch.rand(*batch, agents, 2, generator=g) - 0.5) * 4.0
    heading = torch.rand(*batch, agents, generator=g) * 2 * math.pi
    turn = (torch.rand(steps, *batch, agents, generator=g) - 0.5) * 0.4
    angles = heading + torch.cumsum(turn, 0)
    speed = 0.05 + 0.05 * torch.rand(*batch, agents, generator=g)
    delta = torch.stack((angles.cos(), angles.sin()), -1) * speed[..., None]
    delta[:robot_still, ..., 0, :] = 0.0
    return torch.cat((start[None], start[None] + torch.cumsum(delta, 0)), 0)
