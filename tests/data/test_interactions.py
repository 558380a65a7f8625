"""The interaction dataset: targets, determinism, episode splits, atomic storage, robot behaviour."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from prism_rl import keys
from prism_rl.data import (
    BehaviourConfig,
    InteractionDataConfig,
    InteractionFrames,
    NoisyGoalSeeker,
    config_from_dict,
    generate_frames,
    load_dataset,
    save_dataset,
    select_targets,
    split_by_episode,
)
from prism_rl.sim import make_config

FRAME_KEYS = ("history", "history_mask", "stiffness", "target", "episode", "step")


def tiny(tmp_path: Path | None = None, **kw) -> InteractionDataConfig:
    values = dict(num_samples=120, num_envs=3, seed=7, progress=False, history=30, stride=10)
    if tmp_path is not None:
        values["path"] = str(tmp_path / "data")
    values.update(kw)
    return InteractionDataConfig(**values).validate()


@pytest.fixture(scope="module")
def frames() -> TensorDict:
    return generate_frames(tiny())


def test_frames_hold_valid_targets(frames: TensorDict) -> None:
    cfg = tiny()
    f, a, t, four = frames["history"].shape
    assert (a, t, four) == (15, cfg.history, 4)
    target = frames["target"]
    assert not target[:, 0].any()  # the robot is never a target
    assert target.any(dim=1).all()  # only frames with at least one target are stored
    assert frames["history_mask"][target].all()  # targets have T valid frames
    mu = frames["stiffness"][target]
    assert torch.isfinite(mu).all() and mu.min() >= 0.0 and mu.max() <= 1.0
    assert torch.isnan(frames["stiffness"][:, 0]).all()
    # interaction filter: another agent valid at the last frame within 2.5 m (distances survive the local frame)
    last = frames["history"][:, :, -1, :2]
    last_valid = frames["history_mask"][:, :, -1]
    dist = torch.linalg.vector_norm(last[:, :, None] - last[:, None], dim=-1)
    dist = dist.masked_fill(~last_valid[:, None, :] | torch.eye(a, dtype=torch.bool), math.inf)
    assert (dist.min(dim=-1).values[target] <= cfg.interaction_radius + 1e-4).all()
    # windows end on recorded steps (stride) and hold frames of one episode (step >= T - 1 for targets)
    assert (frames["step"] % cfg.stride == 0).all()
    assert (frames["step"] >= cfg.history - 1).all()
    # stops at the first frame that reaches num_samples
    counts = target.sum(dim=1)
    assert int(counts.sum()) >= cfg.num_samples > int(counts[:-1].sum())


def test_local_frame_is_robot_anchored(frames: TensorDict) -> None:
    # frame 0 of every window: the robot sits at the origin (TrajectoryHistory's local frame)
    robot_first = frames["history"][:, 0, 0]
    valid = frames["history_mask"][:, 0, 0]
    assert torch.allclose(robot_first[valid, :2], torch.zeros(2), atol=1e-4)
    moving = valid & (robot_first[:, 2:].norm(dim=-1) > 1e-2)
    assert torch.allclose(robot_first[moving, 3], torch.zeros(()), atol=1e-4)  # velocity along +x
    assert (robot_first[moving, 2] > 0).all()


def test_same_seed_same_dataset_bit_for_bit(frames: TensorDict) -> None:
    again = generate_frames(tiny())
    for k in FRAME_KEYS:
        assert torch.equal(frames[k].nan_to_num(-9.0), again[k].nan_to_num(-9.0)), k
    other = generate_frames(tiny(seed=8))
    assert not torch.equal(frames["stiffness"][:5].nan_to_num(0), other["stiffness"][:5].nan_to_num(0))


def test_split_by_episode_disjoint_and_complete(frames: TensorDict) -> None:
    splits = split_by_episode(frames, (0.6, 0.2, 0.2), seed=1)
    eps = {k: set(v["episode"].tolist()) for k, v in splits.items()}
    assert not eps["train"] & eps["val"] and not eps["train"] & eps["test"] and not eps["val"] & eps["test"]
    assert sum(v.batch_size[0] for v in splits.values()) == frames.batch_size[0]
    assert eps["train"] | eps["val"] | eps["test"] == set(frames["episode"].tolist())
    n_eps = len(set(frames["episode"].tolist()))
    assert len(eps["train"]) == round(0.6 * n_eps)
    again = split_by_episode(frames, (0.6, 0.2, 0.2), seed=1)
    assert all(torch.equal(again[k]["episode"], splits[k]["episode"]) for k in splits)


def test_save_load_roundtrip_atomic(tmp_path: Path, frames: TensorDict) -> None:
    cfg = tiny(tmp_path)
    path = save_dataset(split_by_episode(frames, cfg.split, cfg.seed), cfg, cfg.path)
    assert sorted(p.name for p in path.parent.iterdir()) == ["data"]  # no temporary directory left
    meta = json.loads((path / "meta.json").read_text())
    assert meta["format_version"] == 1
    loaded = load_dataset(path, expected=cfg)
    splits = split_by_episode(frames, cfg.split, cfg.seed)
    for name, data in loaded.items():
        assert isinstance(data, InteractionFrames)
        assert meta["splits"][name]["targets"] == data.num_targets
        for k in FRAME_KEYS:
            assert torch.equal(data.frames[k].nan_to_num(-9.0), splits[name][k].nan_to_num(-9.0)), (name, k)
    with pytest.raises(FileExistsError, match="overwrite=True"):
        save_dataset(splits, cfg, cfg.path)
    save_dataset(splits, cfg, cfg.path, overwrite=True)
    assert sorted(p.name for p in path.parent.iterdir()) == ["data"]
    with pytest.raises(ValueError, match="stride: stored 10, requested 5"):
        load_dataset(path, expected=tiny(tmp_path, stride=5))
    with pytest.raises(FileNotFoundError, match="prism-build-interactions"):
        load_dataset(tmp_path / "nowhere")


def test_dataset_content_checksum(tmp_path: Path, frames: TensorDict) -> None:
    from prism_rl.data import DatasetError

    cfg = tiny(tmp_path)
    path = save_dataset(split_by_episode(frames, cfg.split, cfg.seed), cfg, cfg.path)
    meta = json.loads((path / "meta.json").read_text())
    assert all(len(meta["splits"][name]["sha256"]) == 64 for name in ("train", "val", "test"))
    # one value changed inside a memory-mapped file
    history = path / "train" / "history.memmap"
    raw = bytearray(history.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    history.write_bytes(bytes(raw))
    with pytest.raises(DatasetError, match=r"split 'train' does not match its content checksum"):
        load_dataset(path)
    assert set(load_dataset(path, splits=("val", "test"))) == {"val", "test"}
    # a dataset written before checksums existed still loads
    for split in meta["splits"].values():
        del split["sha256"]
    (path / "meta.json").write_text(json.dumps(meta))
    assert load_dataset(path, splits=("train",))["train"].num_frames == meta["splits"]["train"]["frames"]
    (path / "meta.json").write_text('{"format_version": 1, "spl')
    with pytest.raises(DatasetError, match="meta.json is not readable JSON"):
        load_dataset(path)


def test_batches_crop_padding_slots(frames: TensorDict) -> None:
    data = InteractionFrames(frames)
    batches = list(data.batches(16))
    assert sum(b.batch_size[0] for b in batches) == data.num_frames
    assert sum(int(b["target"].sum()) for b in batches) == data.num_targets
    for b in batches:
        used = b["history_mask"].any(-1).any(0)
        assert used[-1]  # cropped right after the last used slot
    g1, g2 = torch.Generator().manual_seed(0), torch.Generator().manual_seed(0)
    first = [b["episode"] for b in data.batches(16, shuffle=True, generator=g1)]
    second = [b["episode"] for b in data.batches(16, shuffle=True, generator=g2)]
    assert all(torch.equal(x, y) for x, y in zip(first, second))


def test_select_targets_rules() -> None:
    mask = torch.ones(1, 4, 3, dtype=torch.bool)
    mask[0, 3, 0] = False  # slot 3 lacks a frame
    stiffness = torch.tensor([[math.nan, 0.2, 0.5, 0.9]])
    position = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [10.0, 0.0], [1.5, 0.0]]])
    valid = torch.ones(1, 4, dtype=torch.bool)
    got = select_targets(mask, stiffness, position, valid, robot_index=0, interaction_radius=2.5)
    assert got.tolist() == [[False, True, False, False]]  # slot 2 is alone, slot 3 incomplete
    got = select_targets(mask, stiffness, position, valid, robot_index=0, interaction_radius=None)
    assert got.tolist() == [[False, True, True, False]]


def _obs(theta: float, goal=(3.0, 0.0), lidar: float = 25.0, v: float = 0.0) -> TensorDict:
    return TensorDict({
        keys.OBS_ROBOT: torch.tensor([[0.0, 0.0, goal[0], goal[1], theta]]),
        keys.OBS_ROBOT_VELOCITY: torch.tensor([[v, 0.0]]),
        keys.OBS_LIDAR: torch.full((1, 180), lidar),
    }, batch_size=[1])


def test_goal_seeker_steers_toward_goal() -> None:
    quiet = BehaviourConfig(epsilon=0.0, heading_noise_std=0.0)
    sim = make_config("train")
    robot = NoisyGoalSeeker(quiet, sim, 1, torch.Generator().manual_seed(0))
    assert robot(_obs(0.0))[keys.ACTION].item() == 7  # facing the goal: speed up, straight
    assert robot(_obs(-math.pi / 2))[keys.ACTION].item() % 3 == 2  # goal on the left: turn left (+omega)
    assert robot(_obs(math.pi / 2))[keys.ACTION].item() % 3 == 0  # goal on the right: turn right
    blocked = robot(_obs(0.0, lidar=0.2, v=0.3))[keys.ACTION].item()
    assert blocked // 3 == 0  # furniture right ahead: slow down
    cont = NoisyGoalSeeker(quiet, make_config("train", action_space="continuous"), 1, torch.Generator())
    action = cont(_obs(0.0))[keys.ACTION]
    assert action.shape == (1, 2) and action[0, 0] == pytest.approx(0.9 * sim.v_max)


def test_goal_seeker_is_seeded() -> None:
    sim = make_config("train")
    a = NoisyGoalSeeker(BehaviourConfig(epsilon=0.5), sim, 1, torch.Generator().manual_seed(3))
    b = NoisyGoalSeeker(BehaviourConfig(epsilon=0.5), sim, 1, torch.Generator().manual_seed(3))
    seq_a = [a(_obs(0.3))[keys.ACTION].item() for _ in range(30)]
    seq_b = [b(_obs(0.3))[keys.ACTION].item() for _ in range(30)]
    assert seq_a == seq_b and len(set(seq_a)) > 1


@pytest.mark.parametrize(
    "values, error, message",
    [
        ({"num_samples": 0}, ValueError, "data.num_samples=0 must be an integer >= 1"),
        ({"split": [0.5, 0.2, 0.2]}, ValueError, "summing to 1"),
        ({"interaction_radius": -1.0}, ValueError, "interaction_radius=-1.0 must be > 0 or null"),
        ({"behaviour": {"epsilon": 2.0}}, ValueError, "behaviour.epsilon=2.0 must be in \\[0, 1\\]"),
        ({"behaviour": {"eps": 0.1}}, TypeError, "unknown data.behaviour option\\(s\\) \\['eps'\\]"),
        ({"samples": 3}, TypeError, "unknown data option\\(s\\) \\['samples'\\] \\(did you mean num_samples\\?\\)"),
    ],
)
def test_config_errors(values, error, message) -> None:
    with pytest.raises(error, match=message):
        config_from_dict(values)


def test_max_env_steps_error() -> None:
    with pytest.raises(RuntimeError, match="data.max_env_steps=20 reached with 0 of data.num_samples=120"):
        generate_frames(tiny(max_env_steps=20))


def test_build_command_writes_dataset(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "prism_rl.data", f"data.path={out}", "data.num_samples=40",
           "data.num_envs=2", "progress=false", f"hydra.run.dir={tmp_path / 'hydra'}"]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"wrote {out}" in result.stdout
    data = load_dataset(out)
    assert sum(d.num_targets for d in data.values()) >= 40
    assert (out / "config.yaml").read_text().count("num_samples: 40") == 1


def test_small_last_batch_is_merged(frames: TensorDict) -> None:
    data = InteractionFrames(frames[:5].clone())
    data.frames["target"][4] = False
    data.frames["target"][4, 1] = True  # the last frame holds a single target
    sizes = [b.batch_size[0] for b in data.batches(2)]
    assert sizes == [2, 3]
    assert sum(int(b["target"].sum()) for b in data.batches(2)) == data.num_targets
