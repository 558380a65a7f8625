"""The phase-1 interaction dataset: simulated windows of crowd motion with ground-truth stiffness.

Storage unit: a *frame* = one env at one time step, holding the last ``T`` frames of every agent slot
exactly as :class:`~prism_rl.transforms.TrajectoryHistory` produces them at deployment (same local
frame, same finite-difference velocities, same masks). Every human of a frame that has ``T`` valid
frames (and, by default, another agent within the StyleEncoder's gate radius) is a *target*; a
*sample* of the paper is one target with its context (the other agents of its frame). Frames let the
trainer embed a shared context once for all its targets.

A frame (TensorDict, batch ``[F]``):

- ``"history"`` ``[F, A, T, 4]`` float32: ``[px, py, vx, vy]`` in the local frame;
- ``"history_mask"`` ``[F, A, T]`` bool: valid frames;
- ``"stiffness"`` ``[F, A]`` float32: mu per slot (NaN for the robot and padding);
- ``"target"`` ``[F, A]`` bool: the slot is a training target;
- ``"episode"`` ``[F]`` int64: global episode id (the unit of the train/val/test split);
- ``"step"`` ``[F]`` int64: env step of the window's last frame within its episode.

On disk (directory written atomically: built under a temporary name, then ``os.replace``)::

    <path>/config.yaml         the InteractionDataConfig that generated it
    <path>/meta.json           counts per split, format version
    <path>/{train,val,test}/   memory-mapped TensorDicts (``TensorDict.load_memmap``)

Robot behaviour while recording: :class:`NoisyGoalSeeker` (goal seeking with LiDAR obstacle
repulsion, a slowly drifting heading offset and epsilon-random actions). Why: the deployed robot
is a goal-directed navigation policy, so the robot-centred local frame and the robot's role in the
context should look like a robot crossing the crowd toward a goal; the noise diversifies the
encounters (head-on, crossing, overtaking) and keeps the robot from repeating one line.

Build with ``prism-build-interactions`` (``python -m prism_rl.data``), which reads the
``data`` section of ``conf/train_encoder.yaml``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import shutil
import sys
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import torch
from tensordict import TensorDict

from prism_rl import keys
from prism_rl.io import content_sha256
from prism_rl.validation import Checker, ConfigError, UnknownFieldError, unknown_fields

__all__ = [
    "FORMAT_VERSION",
    "DATA_SECTION_OPTIONS",
    "data_schema",
    "DatasetError",
    "check_dataset",
    "verify_dataset",
    "SPLITS",
    "BehaviourConfig",
    "InteractionDataConfig",
    "InteractionFrames",
    "NoisyGoalSeeker",
    "build_dataset",
    "config_from_dict",
    "generate_frames",
    "load_dataset",
    "select_targets",
    "split_by_episode",
]

log = logging.getLogger(__name__)

#: Bumped whenever the on-disk layout changes.
FORMAT_VERSION = 1
SPLITS = ("train", "val", "test")
#: what the histories hold (``InteractionDataConfig.valid_key``): every present human, or the observed ones
VALID_KEYS = (keys.AGENTS_VALID, keys.AGENTS_OBSERVED)
FRAME_KEYS = ("history", "history_mask", "stiffness", "target", "episode", "step")


@dataclass
class BehaviourConfig:
    """The recording robot's behaviour (:class:`NoisyGoalSeeker`).

    Attributes:
        cruise_speed: fraction of ``v_max`` the robot aims for when facing its goal.
        heading_gain: ``omega_des = heading_gain * heading_error`` (rad/s per rad), clipped to ``w_max``.
        avoid_range: LiDAR returns closer than this (m) push the desired heading away.
        avoid_gain: weight of the obstacle repulsion against the unit goal direction.
        slide_gain: weight of the repulsion turned by 90 deg toward the goal's side (slides along
            furniture instead of stalling in front of it).
        stop_range: frontal LiDAR return (within +-30 deg) below this (m): desired speed 0.
        heading_noise_std: stationary std (rad) of the drifting heading offset (an AR(1) process).
        heading_noise_corr: per-step AR(1) coefficient of that offset, in [0, 1).
        epsilon: probability of a uniformly random action at each step.
    """

    cruise_speed: float = 0.9
    heading_gain: float = 2.0
    avoid_range: float = 1.0
    avoid_gain: float = 1.5
    slide_gain: float = 1.0
    stop_range: float = 0.35
    heading_noise_std: float = 0.5
    heading_noise_corr: float = 0.97
    epsilon: float = 0.1

    def validate(self, prefix: str = "data.behaviour.") -> "BehaviourConfig":
        c = Checker(self, prefix).types()
        c.in_range("cruise_speed", 0.0, 1.0, lo_open=True)
        c.nonnegative("heading_gain", "avoid_range", "avoid_gain", "slide_gain", "stop_range", "heading_noise_std")
        c.in_range("heading_noise_corr", 0.0, 1.0, hi_open=True)
        c.in_range("epsilon", 0.0, 1.0)
        c.done()
        return self


@dataclass
class InteractionDataConfig:
    """How the interaction dataset is generated (mirrors ``data:`` in ``conf/train_encoder.yaml``).

    Attributes:
        path: output directory (relative paths are relative to the working directory).
        num_samples: targets to collect in total (a frame holds several); generation stops at the
            first frame that reaches it.
        seed: seeds the env and the robot behaviour: the same config gives the same dataset, bit for bit.
        num_envs: batched ``CrowdNavEnv`` arenas stepped together.
        setting: env setting (``train``, ``less_crowded``, ...; see ``prism_rl.sim.SETTINGS``).
        env: extra ``CrowdNavEnv`` keyword overrides (``SimConfig`` fields).
        history: T, frames per window (paper: 30 = 3 s at 10 Hz).
        stride: env steps between two recorded windows of one env (10: the encoder's schedule).
        interaction_radius: a human is a target only if another valid agent (robot included) is
            within this distance (m) at the window's last frame; matches ``StyleEncoder``'s gate
            radius (2.5 m), so training sees the windows the deployed encoder updates on. None: no filter.
        split: fractions of *episodes* in train / val / test.
        max_env_steps: safety cap on batched env steps (a clear error when too few targets appear).
        valid_key: which slots the histories hold, as ``prism_transforms(valid_key=...)`` at
            deployment: ``("agents", "valid")`` (every present human) or ``("agents", "observed")``
            (the humans in the robot's line of sight, the perception-faithful choice: a target needs
            ``T`` observed frames and the gate counts observed agents). Hydra:
            ``++data.valid_key=[agents,observed]`` (``++``: whether or not the YAML names the field).
        progress: show a tqdm bar.
        behaviour: :class:`BehaviourConfig`.
    """

    path: str = "outputs/datasets/interactions"
    num_samples: int = 100_000
    seed: int = 0
    num_envs: int = 32
    setting: str = "train"
    env: dict[str, Any] = field(default_factory=dict)
    history: int = 30
    stride: int = 10
    interaction_radius: float | None = 2.5
    split: tuple[float, float, float] = (0.8, 0.1, 0.1)
    max_env_steps: int = 200_000
    valid_key: tuple[str, ...] = VALID_KEYS[0]
    progress: bool = True
    behaviour: BehaviourConfig = field(default_factory=BehaviourConfig)

    def validate(self, prefix: str = "data.") -> "InteractionDataConfig":
        """Every field (:mod:`prism_rl.validation`), ``env`` as a :class:`~prism_rl.sim.SimConfig` of
        ``setting``, and ``behaviour``; one ``ConfigError`` lists every problem."""
        from prism_rl.sim import env_config

        c = Checker(self, prefix).types(skip=("behaviour",))
        c.nested("behaviour")
        for name in ("num_samples", "num_envs", "history", "stride", "max_env_steps"):
            c.at_least(name, 1)
        c.nonnegative("seed")
        c.require(self.interaction_radius is None or self.interaction_radius > 0, "interaction_radius",
                  "must be > 0 or null")
        if isinstance(self.valid_key, list):
            self.valid_key = tuple(self.valid_key)
        c.require(self.valid_key in VALID_KEYS, "valid_key",
                  f"must be one of {', '.join('[' + ','.join(k) + ']' for k in VALID_KEYS)}")
        split = self.split
        c.require(min(split) > 0 and math.isclose(sum(split), 1.0, abs_tol=1e-6), "split",
                  "must be three fractions (train, val, test) > 0 summing to 1 (the encoder's training picks "
                  "its best epoch on val and reports test: an empty split would be written otherwise)")
        try:
            env_config({**self.env, "setting": self.setting}, f"{prefix}env.")
        except UnknownFieldError:
            raise
        except ConfigError as err:
            c.add(err)
        c.done()
        return self

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["split"] = list(self.split)
        d["valid_key"] = list(self.valid_key)
        return d

    def generation_dict(self) -> dict[str, Any]:
        """The fields that determine the data (``path`` and ``progress`` do not)."""
        d = self.to_dict()
        d.pop("path")
        d.pop("progress")
        if d["env"].get("regime") == "default":  # the default regime sets nothing: same data as no regime
            d["env"] = {k: v for k, v in d["env"].items() if k != "regime"}
        return d

    def generation_differences(self, recorded: dict[str, Any] | None) -> list[tuple[str, Any, Any]]:
        """``(field, recorded value, this config's value)`` for every field of :meth:`generation_dict`
        in which the data config ``recorded`` (a plain dict, as saved) differs from this one.

        Raises:
            TypeError, ValueError: ``recorded`` is not a valid data config (:func:`config_from_dict`).
        """
        theirs, mine = config_from_dict(recorded).generation_dict(), self.generation_dict()
        return [(k, theirs.get(k), mine[k]) for k in sorted(mine) if theirs.get(k) != mine[k]]


def config_from_dict(values: dict[str, Any] | None) -> InteractionDataConfig:
    """:class:`InteractionDataConfig` from a plain (e.g. Hydra) dict, validated; unknown keys raise
    :class:`~prism_rl.validation.UnknownFieldError` (a ``TypeError``) naming the valid ones."""
    values = dict(values or {})
    unknown_fields(InteractionDataConfig, values, "data", what="data option")
    behaviour = values.pop("behaviour", None) or {}
    if not isinstance(behaviour, Mapping):
        raise ConfigError(f"data.behaviour={behaviour!r} must be a mapping of BehaviourConfig fields")
    unknown_fields(BehaviourConfig, behaviour, "data.behaviour", what="data.behaviour option")
    if values.get("env") is None:
        values.pop("env", None)
    return InteractionDataConfig(behaviour=BehaviourConfig(**behaviour), **values).validate()


# ----------------------------------------------------------------------------- robot behaviour
class NoisyGoalSeeker:
    """Scripted robot for data generation: ``td -> td`` with ``"action"`` set, for a batch ``[N]``.

    Reads ``OBS_ROBOT`` ``[N, 5]`` (``[px, py, gx, gy, theta]``), ``OBS_ROBOT_VELOCITY`` ``[N, 2]``
    (``[v, omega]``) and ``OBS_LIDAR`` ``[N, R]`` (ray ``k`` at ``theta + 2 pi k / R``). The desired
    direction is the unit goal direction plus ``avoid_gain`` times a repulsion from LiDAR returns
    closer than ``avoid_range``, turned by a drifting AR(1) heading offset; the desired speed is
    ``cruise_speed * v_max * max(cos(error), 0)`` (0 when an obstacle is right ahead). Discrete envs
    get the action whose ``(dv, domega)`` lands closest to the desired ``(v, omega)``; continuous envs
    get ``(v, omega)`` itself. With probability ``epsilon`` the action is uniformly random.

    Args:
        cfg: :class:`BehaviourConfig`.
        sim_cfg: the env's ``SimConfig`` (``v_max``, ``w_max``, ``dt``, action space and deltas).
        num_envs: N.
        generator: a seeded ``torch.Generator``: its draws are the only randomness.
    """

    def __init__(self, cfg: BehaviourConfig, sim_cfg, num_envs: int, generator: torch.Generator):
        self.cfg = cfg.validate()
        self.sim = sim_cfg
        self.generator = generator
        self.discrete = sim_cfg.action_space == "discrete"
        self.dv = torch.tensor(sim_cfg.action_dv, dtype=torch.float32)
        self.dw = torch.tensor(sim_cfg.action_dw, dtype=torch.float32)
        self.offset = torch.zeros(num_envs)
        self._ray_angles: torch.Tensor | None = None

    def _rand(self, *shape: int) -> torch.Tensor:
        return torch.rand(*shape, generator=self.generator)

    def __call__(self, td: TensorDict) -> TensorDict:
        cfg, sim = self.cfg, self.sim
        robot = td.get(keys.OBS_ROBOT).float()
        vel = td.get(keys.OBS_ROBOT_VELOCITY).float()
        lidar = td.get(keys.OBS_LIDAR).float()
        n, r = lidar.shape
        if self._ray_angles is None or self._ray_angles.shape[0] != r:
            self._ray_angles = torch.arange(r, dtype=torch.float32) * (2 * math.pi / r)
        theta = robot[:, 4]
        to_goal = robot[:, 2:4] - robot[:, 0:2]
        goal_angle = torch.atan2(to_goal[:, 1], to_goal[:, 0]) - theta  # robot frame
        direction = torch.stack([torch.cos(goal_angle), torch.sin(goal_angle)], dim=1)
        # repulsion from close LiDAR returns, in the robot frame
        push = ((cfg.avoid_range - lidar) / max(cfg.avoid_range, 1e-6)).clamp_min(0.0)  # [N, R]
        rays = torch.stack([torch.cos(self._ray_angles), torch.sin(self._ray_angles)], dim=1)  # [R, 2]
        away = -(push @ rays) / max(r / 36.0, 1.0)  # [N, 2], points away from close returns
        # slide along obstacles toward the goal's side (avoids the potential field's dead ends)
        side = torch.sign(direction[:, 0] * away[:, 1] - direction[:, 1] * away[:, 0])
        side = torch.where(side == 0, torch.ones_like(side), side)
        tangent = torch.stack([away[:, 1], -away[:, 0]], dim=1) * side[:, None]
        direction = direction + cfg.avoid_gain * away + cfg.slide_gain * tangent
        # drifting heading offset (AR(1) with stationary std heading_noise_std)
        noise = torch.randn(n, generator=self.generator)
        rho = cfg.heading_noise_corr
        self.offset = rho * self.offset + math.sqrt(1.0 - rho * rho) * cfg.heading_noise_std * noise
        error = torch.atan2(direction[:, 1], direction[:, 0]) + self.offset
        error = torch.atan2(torch.sin(error), torch.cos(error))
        w_des = (cfg.heading_gain * error).clamp(-sim.w_max, sim.w_max)
        v_des = cfg.cruise_speed * sim.v_max * torch.cos(error).clamp_min(0.0)
        front = (self._ray_angles < math.pi / 6) | (self._ray_angles > 2 * math.pi - math.pi / 6)
        blocked = (lidar[:, front] < cfg.stop_range).any(dim=1)
        v_des = torch.where(blocked, torch.zeros_like(v_des), v_des)
        explore = self._rand(n) < cfg.epsilon
        if self.discrete:
            iv = ((vel[:, :1] + self.dv - v_des[:, None]).abs()).argmin(dim=1)
            iw = ((vel[:, 1:2] + self.dw - w_des[:, None]).abs()).argmin(dim=1)
            action = iv * len(self.dw) + iw
            random_action = (self._rand(n) * (len(self.dv) * len(self.dw))).long()
            action = torch.where(explore, random_action, action)
        else:
            action = torch.stack([v_des, w_des], dim=1)
            lo = torch.tensor([-sim.v_max, -sim.w_max])
            random_action = lo + 2 * (-lo) * self._rand(n, 2)
            action = torch.where(explore[:, None], random_action, action)
        td.set(keys.ACTION, action)
        return td


# ----------------------------------------------------------------------------- generation
def select_targets(
    history_mask: torch.Tensor,
    stiffness: torch.Tensor,
    position: torch.Tensor,
    valid: torch.Tensor,
    robot_index: int,
    interaction_radius: float | None,
) -> torch.Tensor:
    """Training targets ``[N, A]`` bool of one step.

    A target is a non-robot slot with all ``T`` frames valid in ``history_mask`` ``[N, A, T]``, a
    finite ``stiffness`` ``[N, A]``, and (unless ``interaction_radius`` is None) another valid agent
    (``valid`` ``[N, A]``) within ``interaction_radius`` of it at ``position`` ``[N, A, 2]``.
    """
    target = history_mask.all(dim=-1) & torch.isfinite(stiffness) & valid
    target[:, robot_index] = False
    if interaction_radius is not None:
        dist = torch.linalg.vector_norm(position.unsqueeze(2) - position.unsqueeze(1), dim=-1)  # [N, A, A]
        a = dist.shape[-1]
        others = valid.unsqueeze(1) & ~torch.eye(a, dtype=torch.bool, device=dist.device)
        near = ((dist <= interaction_radius) & others).any(dim=-1)
        target = target & near
    return target


def _make_env(cfg: InteractionDataConfig):
    # Imported here: the env pulls in PyBullet; loading a dataset must not need it.
    from torchrl.envs import TransformedEnv

    from prism_rl.envs import CrowdNavEnv
    from prism_rl.transforms import TrajectoryHistory

    # privileged: the targets' true mu is the dataset's label
    base = CrowdNavEnv(num_envs=cfg.num_envs, setting=cfg.setting, seed=cfg.seed, privileged=True, **cfg.env)
    env = TransformedEnv(base, TrajectoryHistory(T=cfg.history, dt=base.config.dt, valid_key=tuple(cfg.valid_key)))
    return env, base.config


def generate_frames(cfg: InteractionDataConfig) -> TensorDict:
    """Run the batched env with :class:`NoisyGoalSeeker` and return the recorded frames ``[F]``.

    Deterministic for a given config. Raises ``RuntimeError`` when ``max_env_steps`` is reached
    with fewer than ``num_samples`` targets.
    """
    from tqdm.auto import tqdm

    cfg.validate()
    env, sim_cfg = _make_env(cfg)
    generator = torch.Generator().manual_seed(cfg.seed)
    robot = NoisyGoalSeeker(cfg.behaviour, sim_cfg, cfg.num_envs, generator)
    n = cfg.num_envs
    episode = torch.arange(n, dtype=torch.int64)  # global episode id per env
    next_episode = n
    step = torch.zeros(n, dtype=torch.int64)
    chunks: list[TensorDict] = []
    collected = 0
    bar = tqdm(total=cfg.num_samples, desc="interaction samples", unit="target", disable=not cfg.progress)
    try:
        td = env.reset()
        for _ in range(cfg.max_env_steps):
            td = robot(td)
            td, td_next = env.step_and_maybe_reset(td)
            nxt = td.get("next")
            step += 1
            record = (step % cfg.stride) == 0
            if bool(record.any()):
                history = nxt.get(keys.PRISM_HISTORY)
                mask = nxt.get(keys.PRISM_HISTORY_MASK)
                stiffness = nxt.get(keys.AGENTS_STIFFNESS).float()
                target = select_targets(
                    mask, stiffness, nxt.get(keys.AGENTS_POSITION).float(), nxt.get(tuple(cfg.valid_key)),
                    robot_index=0, interaction_radius=cfg.interaction_radius,
                )
                keep = record & target.any(dim=1)
                if bool(keep.any()):
                    chunk = TensorDict(
                        {
                            "history": history[keep].float(),
                            "history_mask": mask[keep].bool(),
                            "stiffness": stiffness[keep],
                            "target": target[keep],
                            "episode": episode[keep].clone(),
                            "step": step[keep].clone(),
                        },
                        batch_size=[int(keep.sum())],
                    )
                    # stop exactly at the first frame that reaches num_samples
                    counts = chunk["target"].sum(dim=1).cumsum(0)
                    need = cfg.num_samples - collected
                    if int(counts[-1]) >= need:
                        last = int(torch.searchsorted(counts, torch.tensor(need)))
                        chunk = chunk[: last + 1]
                    chunks.append(chunk)
                    got = int(chunk["target"].sum())
                    collected += got
                    bar.update(got)
                    if collected >= cfg.num_samples:
                        break
            done = nxt.get(keys.DONE).reshape(n)
            if bool(done.any()):
                k = int(done.sum())
                episode[done] = torch.arange(next_episode, next_episode + k, dtype=torch.int64)
                next_episode += k
                step[done] = 0
            td = td_next
        else:
            raise RuntimeError(
                f"data.max_env_steps={cfg.max_env_steps} reached with {collected} of data.num_samples="
                f"{cfg.num_samples} targets; raise max_env_steps or lower num_samples"
            )
    finally:
        bar.close()
        env.close()
    return torch.cat(chunks, dim=0)


def split_by_episode(frames: TensorDict, fractions=(0.8, 0.1, 0.1), seed: int = 0) -> dict[str, TensorDict]:
    """Split frames ``[F]`` into ``train``/``val``/``test`` by episode: the unique episode ids are
    shuffled with ``seed`` and cut by ``fractions``, so no episode is in two splits.

    Frames keep their recorded order within a split.
    """
    episodes = frames["episode"].unique(sorted=True)
    g = torch.Generator().manual_seed(seed)
    shuffled = episodes[torch.randperm(episodes.numel(), generator=g)]
    bounds = [0]
    acc = 0.0
    for frac in fractions:
        acc += float(frac)
        bounds.append(int(round(acc * episodes.numel())))
    bounds[-1] = episodes.numel()
    out = {}
    for name, lo, hi in zip(SPLITS, bounds[:-1], bounds[1:]):
        chosen = shuffled[lo:hi]
        keep = torch.isin(frames["episode"], chosen)
        out[name] = frames[keep]
    return out


# ----------------------------------------------------------------------------- storage
def _yaml_dump(data: dict[str, Any]) -> str:
    from omegaconf import OmegaConf

    return OmegaConf.to_yaml(OmegaConf.create(data))


def save_dataset(
    splits: dict[str, TensorDict], cfg: InteractionDataConfig, path: str | Path, overwrite: bool = False,
    extra_meta: dict[str, Any] | None = None,
) -> Path:
    """Write ``splits`` and ``cfg`` to ``path`` atomically (temporary sibling directory, then
    ``os.replace``). An existing dataset is replaced only with ``overwrite=True``. ``extra_meta``
    (e.g. the generation time) goes into ``meta.json``; the data files do not depend on it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists() and not overwrite:
        raise FileExistsError(f"dataset {path} exists; pass overwrite=True (data.overwrite=true) to rebuild it")
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"))
    try:
        meta = {"format_version": FORMAT_VERSION, **(extra_meta or {}), "splits": {}}
        for name in SPLITS:
            td = splits[name]
            td.memmap(tmp / name)
            meta["splits"][name] = {
                "frames": int(td.batch_size[0]),
                "targets": int(td["target"].sum()),
                "episodes": int(td["episode"].unique().numel()),
                "sha256": content_sha256(td.to_dict()),
            }
        (tmp / "config.yaml").write_text(_yaml_dump(cfg.to_dict()))
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
        if path.exists():
            trash = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".old"))
            os.replace(path, trash / "old")
            os.replace(tmp, path)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def build_dataset(cfg: InteractionDataConfig, overwrite: bool = False) -> Path:
    """Generate, split by episode and save the dataset described by ``cfg`` at ``cfg.path``."""
    cfg.validate()
    path = Path(cfg.path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"dataset {path} exists; pass overwrite=True (data.overwrite=true) to rebuild it")
    import time

    start = time.perf_counter()
    frames = generate_frames(cfg)
    seconds = time.perf_counter() - start
    return save_dataset(split_by_episode(frames, cfg.split, cfg.seed), cfg, path, overwrite=overwrite,
                        extra_meta={"generation_seconds": round(seconds, 1)})


class InteractionFrames:
    """One split of the dataset in memory: a TensorDict of frames ``[F]`` (see module docstring).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> f, a, t = 3, 4, 5
        >>> td = TensorDict({
        ...     "history": torch.zeros(f, a, t, 4), "history_mask": torch.ones(f, a, t, dtype=torch.bool),
        ...     "stiffness": torch.rand(f, a), "target": torch.tensor([[False, True, True, False]] * f),
        ...     "episode": torch.arange(f), "step": torch.zeros(f, dtype=torch.long)}, batch_size=[f])
        >>> data = InteractionFrames(td)
        >>> data.num_frames, data.num_targets
        (3, 6)
        >>> [b.batch_size[0] for b in data.batches(2)]
        [2, 1]
    """

    def __init__(self, frames: TensorDict):
        missing = [k for k in FRAME_KEYS if k not in frames.keys()]
        if missing:
            raise KeyError(f"InteractionFrames: frames lack key(s) {missing}; required: {', '.join(FRAME_KEYS)}")
        if frames.batch_dims != 1:
            raise ValueError(f"InteractionFrames: frames must have batch size [F], got {list(frames.batch_size)}")
        self.frames = frames

    def __len__(self) -> int:
        return self.num_frames

    @property
    def num_frames(self) -> int:
        return int(self.frames.batch_size[0])

    @property
    def num_targets(self) -> int:
        return int(self.frames["target"].sum())

    @property
    def num_agents(self) -> int:
        return int(self.frames["history"].shape[1])

    @property
    def history_length(self) -> int:
        return int(self.frames["history"].shape[2])

    def batches(
        self, batch_frames: int, shuffle: bool = False, generator: torch.Generator | None = None,
        crop_agents: bool = True, min_targets: int = 2,
    ) -> Iterator[TensorDict]:
        """Minibatches of ``batch_frames`` frames (the last may be smaller).

        A last batch with fewer than ``min_targets`` targets is merged into the one before it (RnC
        needs two samples), so every target is in exactly one batch. With ``crop_agents`` the agent
        axis is cut after the last slot that holds any valid frame in the batch (padding slots carry
        no information; the encoder masks them anyway).
        """
        if batch_frames < 1:
            raise ValueError(f"batch_frames must be >= 1, got {batch_frames}")
        n = self.num_frames
        order = torch.randperm(n, generator=generator) if shuffle else torch.arange(n)
        starts = list(range(0, n, batch_frames))
        if len(starts) > 1 and int(self.frames["target"][order[starts[-1]:]].sum()) < min_targets:
            starts.pop()
        bounds = starts[1:] + [n]
        for lo, hi in zip(starts, bounds):
            batch = self.frames[order[lo:hi]]
            if crop_agents:
                used = batch["history_mask"].any(dim=-1).any(dim=0)  # [A]
                last = int(used.nonzero().max()) + 1 if bool(used.any()) else 1
                if last < batch["history"].shape[1]:
                    batch = TensorDict(
                        {k: (v[:, :last] if v.dim() >= 2 else v) for k, v in batch.items()},
                        batch_size=batch.batch_size,
                    )
            yield batch


def _read_config(path: Path) -> dict[str, Any]:
    from omegaconf import OmegaConf

    return OmegaConf.to_container(OmegaConf.load(path / "config.yaml"), resolve=True)


class DatasetError(ValueError):
    """A dataset that cannot be read or does not match what was asked (the message names the path)."""


def check_dataset(path: str | Path, expected: InteractionDataConfig | None = None) -> dict[str, Any]:
    """Read and check a saved dataset's ``meta.json`` (and, with ``expected``, its generating config)
    without loading the tensors; returns the metadata.

    Raises:
        FileNotFoundError: no dataset at ``path``.
        DatasetError: an unreadable ``meta.json`` / ``config.yaml``, another format version, or (with
            ``expected``) another generating config (every field but ``path`` and ``progress``).
    """
    path = Path(path)
    meta_file = path / "meta.json"
    if not meta_file.exists():
        raise FileNotFoundError(
            f"no interaction dataset at {path} (missing meta.json); build it with "
            f"`prism-build-interactions data.path={path}` (python -m prism_rl.data)"
        )
    try:
        meta = json.loads(meta_file.read_text())
    except (OSError, ValueError) as err:
        raise DatasetError(f"dataset {path}: {meta_file.name} is not readable JSON ({err})") from None
    if not isinstance(meta, dict) or meta.get("format_version") != FORMAT_VERSION:
        version = meta.get("format_version") if isinstance(meta, dict) else None
        raise DatasetError(
            f"dataset {path} has format_version {version}, this code reads {FORMAT_VERSION}; rebuild it"
        )
    if expected is not None:
        try:
            diff = expected.generation_differences(_read_config(path))
        except Exception as err:  # missing or malformed config.yaml
            raise DatasetError(f"dataset {path}: config.yaml is missing or invalid ({err})") from None
        if diff:
            detail = "; ".join(f"{k}: stored {stored!r}, requested {wanted!r}" for k, stored, wanted in diff)
            raise DatasetError(
                f"dataset {path} was generated with a different config ({detail}); rebuild it with "
                "data.overwrite=true or point data.path elsewhere"
            )
    return meta


def verify_dataset(path: str | Path, expected: InteractionDataConfig | None = None, splits=SPLITS) -> dict[str, Any]:
    """:func:`check_dataset`, then every split read through its memory map (nothing copied into
    memory) and checked against its content checksum in ``meta.json``. What a command runs before
    any work on a dataset it will read; returns the metadata.

    Raises:
        FileNotFoundError: no dataset at ``path``.
        DatasetError: see :func:`check_dataset`; a split that is missing or cannot be read, or does
            not match its checksum (modified or corrupted files).
    """
    path = Path(path)
    meta = check_dataset(path, expected)
    for name in splits:
        try:
            actual = content_sha256(TensorDict.load_memmap(path / name).to_dict())
        except Exception as err:
            raise DatasetError(f"dataset {path}: split {name!r} cannot be read ({type(err).__name__}: {err}); "
                               "rebuild it with data.overwrite=true") from None
        stored = (meta.get("splits") or {}).get(name, {}).get("sha256")
        if stored is not None and stored != actual:
            raise DatasetError(f"dataset {path}: split {name!r} does not match its content checksum in meta.json "
                               "(modified or corrupted files); rebuild it with data.overwrite=true")
    return meta


def load_dataset(
    path: str | Path, splits=SPLITS, expected: InteractionDataConfig | None = None
) -> dict[str, InteractionFrames]:
    """Load splits of a saved dataset into memory (``{split: InteractionFrames}``).

    :func:`check_dataset` first; each split's content checksum (``meta.json``, written by
    :func:`save_dataset`; datasets written before it existed have none) is verified after loading.

    Raises:
        FileNotFoundError: no dataset at ``path``.
        DatasetError: see :func:`check_dataset`; a split that cannot be read, or whose content does
            not match its checksum (modified or corrupted files).
        KeyError: an unknown split name.
    """
    path = Path(path)
    meta = check_dataset(path, expected)
    out = {}
    for name in splits:
        if name not in SPLITS:
            raise KeyError(f"unknown split {name!r}; valid splits: {', '.join(SPLITS)}")
        try:
            td = TensorDict.load_memmap(path / name).to_tensordict()  # copy into RAM, detach from the files
        except Exception as err:
            raise DatasetError(f"dataset {path}: split {name!r} cannot be read ({type(err).__name__}: {err})") from None
        stored = (meta.get("splits") or {}).get(name, {}).get("sha256")
        if stored is not None and stored != content_sha256(td.to_dict()):
            raise DatasetError(f"dataset {path}: split {name!r} does not match its content checksum in meta.json "
                               "(modified or corrupted files); rebuild it with data.overwrite=true")
        out[name] = InteractionFrames(td)
    return out


#: the ``data:`` section's options beside :class:`InteractionDataConfig`'s fields (``conf/train_encoder.yaml``):
#: ``build_if_missing`` builds the dataset when ``data.path`` holds none (``prism-rl train-encoder``, single
#: runs), ``overwrite`` rebuilds an existing one (both commands)
DATA_SECTION_OPTIONS: dict[str, bool] = {"build_if_missing": False, "overwrite": False}


def data_schema():
    """The schema of the ``data:`` section: :class:`InteractionDataConfig` plus :data:`DATA_SECTION_OPTIONS`."""
    from prism_rl.validation import schema

    return schema(InteractionDataConfig, name="InteractionDataSchema", extra=DATA_SECTION_OPTIONS)


def regime_argv(argv: list[str]) -> list[str]:
    """``regime=<name>`` (any Hydra prefix) -> ``regime@data.env=<name>``: ``conf/train_encoder.yaml``
    places the regime under ``data.env``, and both of its commands accept the same one override as
    ``prism-train`` and ``prism-eval``."""
    out = []
    for arg in argv:
        head, sep, value = arg.partition("=")
        out.append(f"{head[: len(head) - len('regime')]}regime@data.env={value}"
                   if sep and head.lstrip("+~") == "regime" else arg)
    return out


def _build_config(values: Mapping[str, Any]) -> tuple[InteractionDataConfig, bool]:
    """``prism-build-interactions``: the ``data`` section of a resolved ``conf/train_encoder.yaml``
    -> ``(config, overwrite)``, validated; an existing dataset without ``data.overwrite=true`` is refused."""
    data = dict(values.get("data") or {})
    overwrite = data.pop("overwrite", DATA_SECTION_OPTIONS["overwrite"])
    data.pop("build_if_missing", None)  # a trainer option
    if not isinstance(overwrite, bool):
        raise ConfigError(f"data.overwrite={overwrite!r} must be true or false")
    cfg = config_from_dict(data)
    if Path(cfg.path).exists() and not overwrite:
        raise FileExistsError(f"dataset {cfg.path} exists; pass overwrite=True (data.overwrite=true) to rebuild it")
    return cfg, overwrite


def main(argv: list[str] | None = None) -> None:
    """``prism-build-interactions``: build the dataset from the ``data`` section of
    ``conf/train_encoder.yaml`` (Hydra overrides as ``data.num_samples=20000``); the config is checked
    before anything is written (:func:`prism_rl.launch.hydra_app`)."""
    from prism_rl.invocation import invoked_as
    from prism_rl.launch import hydra_app

    argv = regime_argv(list(sys.argv[1:] if argv is None else argv))

    def _job(built: tuple[InteractionDataConfig, bool], _run_dir) -> None:
        data_cfg, overwrite = built
        path = build_dataset(data_cfg, overwrite=overwrite)
        meta = json.loads((path / "meta.json").read_text())
        took = f" in {meta['generation_seconds']} s" if "generation_seconds" in meta else ""
        log.info(f"wrote {path}{took}: " + ", ".join(
            f"{k} {v['targets']} targets / {v['frames']} frames / {v['episodes']} episodes"
            for k, v in meta["splits"].items()))

    hydra_app(invoked_as("build-interactions", "prism-build-interactions"), "train_encoder",
              lambda values, _dir: _build_config(values), _job, argv,
              job_name="interactions")


def register_schemas() -> None:
    """Store ``schema/interaction_data`` (:func:`data_schema`) in Hydra's ``ConfigStore``: ``conf/train_encoder.yaml``
    places it at ``data``, so ``prism-rl build-interactions``, which reads that section alone and does not
    import the encoder trainer, composes the file with every data field typed and overridable. Done when
    this module is imported (Hydra installed)."""
    from hydra.core.config_store import ConfigStore

    # not validation.register_schema: its `name` is the store entry's, and this schema's class has its own
    ConfigStore.instance().store(name="interaction_data", group="schema", node=data_schema(), provider="prism_rl")


try:
    register_schemas()
except ImportError:  # no Hydra (the core install): nothing composes conf/ then
    pass
