"""The policy in its env, outside the optimiser: the training / evaluation env, the frozen encoder
it wraps, statistics of recent episodes and deterministic evaluation episodes.

Used by the trainer (:mod:`prism_rl.train.ppo`), the learning benchmark (:mod:`prism_rl.train.bench`)
and the evaluation of trained checkpoints (:mod:`prism_rl.eval.policies`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch

from prism_rl import keys
from prism_rl.models.height import HeightActorCritic
from prism_rl.train.checkpoint import load_encoder
from prism_rl.train.config import EncoderRef, TrainConfig

__all__ = ["EPISODE_RETURN_KEY", "default_env_factory", "load_frozen_encoder", "build_env", "worker_env",
           "EpisodeWindow", "evaluate_policy", "record_episode"]

EPISODE_RETURN_KEY = "episode_reward"


def default_env_factory(num_envs: int, seed: int, device: str, env_cfg: Mapping[str, Any]):
    """``CrowdNavEnv`` from the run's env mapping (``privileged: true`` in it adds the ground-truth
    keys: :func:`build_env` sets it for the variants that read them)."""
    from prism_rl.envs import CrowdNavEnv

    env_cfg = dict(env_cfg)
    setting = env_cfg.pop("setting")
    env_cfg.pop("name", None)
    return CrowdNavEnv(num_envs=num_envs, setting=setting, seed=seed, device=device, **env_cfg)


def load_frozen_encoder(ref: EncoderRef, device: str) -> torch.nn.Module:
    """The frozen PRISM encoder: from a phase-1 checkpoint, or untrained (smoke tests)."""
    from prism_rl.models import PrismEncoder, PrismEncoderConfig

    if ref.checkpoint is None:
        encoder = PrismEncoder(PrismEncoderConfig(**dict(ref.config)))
    else:
        encoder = load_encoder(ref.checkpoint, map_location="cpu")
    encoder.eval()
    encoder.requires_grad_(False)
    return encoder.to(device)


def build_env(cfg: TrainConfig, num_envs: int, seed: int, net: HeightActorCritic,
              encoder: torch.nn.Module | None, env_factory: Callable | None = None):
    """The training / evaluation env: base env [+ PRISM transforms] [+ the shuffle control of
    ``policy.input_control``] + InitTracker + primer + RewardSum.

    The factory's env mapping holds ``privileged: true`` for the variants that read ground truth
    (:func:`~prism_rl.models.height.variant_needs_privileged`), so only those envs output it."""
    from torchrl.envs import Compose, InitTracker, RewardSum, TransformedEnv

    from prism_rl.models.height import variant_needs_privileged

    factory = env_factory or default_env_factory
    env_cfg = dict(cfg.env)
    if variant_needs_privileged(cfg.policy.variant):
        env_cfg["privileged"] = True
    base = factory(num_envs, seed, cfg.device, env_cfg)
    transforms = []
    if cfg.policy.variant == "prism":
        from prism_rl.transforms import prism_transforms

        # the policy reads z and alpha only: the history is computed for the envs due for an
        # encoder run alone and not kept in the collected data (same z, alpha; cfg.prism may override)
        style = prism_transforms(encoder, **{"history_output": "when_encoding", **dict(cfg.prism)})
        transforms += list(style.transforms) if isinstance(style, Compose) else (
            list(style) if isinstance(style, (list, tuple)) else [style])
    if cfg.policy.input_control == "shuffled":  # the control: each extra input attached to the wrong human
        from prism_rl.models.height import variant_extra_keys
        from prism_rl.transforms.edits import ShuffleAgentRows

        extras = variant_extra_keys(cfg.policy.variant)
        transforms += [ShuffleAgentRows(list(extras), seed=seed)] if extras else []
    transforms += [InitTracker(), net.make_primer(), RewardSum(in_keys=[keys.REWARD], out_keys=[EPISODE_RETURN_KEY])]
    return TransformedEnv(base, Compose(*transforms))


def worker_env(cfg_values: Mapping[str, Any], num_envs: int, seed: int, encoder: torch.nn.Module | None,
               env_factory: Callable | None):
    """The training env, built inside an async collector's worker process."""
    cfg = TrainConfig.from_dict(cfg_values)
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(seed)
    net = HeightActorCritic(cfg.policy)  # for its GRU primer only
    return build_env(cfg, num_envs, seed, net, encoder, env_factory)


# ============================================================================= episodes
class EpisodeWindow:
    """Statistics of the most recent finished episodes (``("episode", name)`` at ``done``)."""

    NAMES = ("return",) + keys.EPISODE_STATS

    def __init__(self, size: int):
        self.size = size
        self.values = {name: deque(maxlen=size) for name in self.NAMES}
        self.total = 0

    def add(self, data) -> int:
        """Append the episodes that ended in ``data`` ([N, T] or [N]); returns how many."""
        done = data.get(("next", keys.DONE)).reshape(-1)
        if not done.any():
            return 0
        rows = {"return": data.get(("next", EPISODE_RETURN_KEY)).reshape(-1)[done]}
        for name in keys.EPISODE_STATS:
            rows[name] = data.get(("next", keys.EPISODE, name)).reshape(-1)[done]
        for name, vals in rows.items():
            self.values[name].extend(vals.float().cpu().tolist())
        self.total += int(done.sum())
        return int(done.sum())

    def summary(self) -> dict[str, float]:
        """Rates and means over the window; nav time and path length over successful episodes only."""
        if not self.values["return"]:
            return {}
        out = {"return": float(np.mean(self.values["return"]))}
        collision = np.zeros(len(self.values["success"]))
        for name in keys.EPISODE_OUTCOMES:
            rate = np.asarray(self.values[name], dtype=np.float64)
            out[f"{name}_rate"] = float(rate.mean())
            if name.startswith("collision"):
                collision = collision + rate
        out["collision_rate"] = float(collision.mean())
        success = np.asarray(self.values["success"], dtype=bool)
        for name in keys.EPISODE_METRICS:
            vals = np.asarray(self.values[name], dtype=np.float64)
            if name in ("nav_time", "path_length"):
                vals = vals[success]
            if vals.size:
                out[name] = float(vals.mean())
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"values": {k: list(v) for k, v in self.values.items()}, "total": self.total}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        for k, v in state["values"].items():
            self.values[k] = deque(v, maxlen=self.size)
        self.total = int(state["total"])


@torch.no_grad()
def evaluate_policy(env, actor, episodes: int, max_steps: int, seed: int | None = None,
                    window: "EpisodeWindow | None" = None) -> dict[str, float]:
    """Run the first episode of every env of ``env`` (``episodes`` = its batch size) with deterministic
    actions and return success / collision / timeout rates and means (nav time, path length over
    successes). ``seed`` (if given) re-seeds the env first so every call replays the same episodes."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    if seed is not None:
        env.set_seed(seed)
    n = env.batch_size[0]
    if n != episodes:
        raise ValueError(f"evaluation env has {n} envs, expected {episodes}")
    window = EpisodeWindow(n) if window is None else window
    start = window.total
    finished = torch.zeros(n, dtype=torch.bool, device=env.device)
    td = env.reset()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(max_steps):
            td = actor(td)
            td, nxt = env.step_and_maybe_reset(td)
            done = td.get(("next", keys.DONE)).reshape(n)
            new = done & ~finished
            if new.any():
                window.add(td[new])
                finished |= new
            if finished.all():
                break
            td = nxt
    out = window.summary()
    out["episodes"] = float(window.total - start)
    return out


@torch.no_grad()
def record_episode(env, actor, max_steps: int, width: int = 128, height: int = 128) -> np.ndarray | None:
    """Frames ``[T, H, W, 3]`` uint8 of the first episode of env 0 of ``env`` (deterministic actions):
    one before every action and the final state. None when the base env cannot render
    (``render(env_index, width, height)``, as :meth:`prism_rl.envs.CrowdNavEnv.render`)."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    base = getattr(env, "base_env", env)
    render = getattr(base, "render", None)
    if not callable(render):
        return None
    frames = []

    def policy(td):
        frames.append(render(0, width, height))
        return actor(td)

    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.reset()
        env.rollout(max_steps, policy, tensordict=td, auto_reset=False, break_when_any_done=True)
    frames.append(render(0, width, height))
    return np.stack(frames)
