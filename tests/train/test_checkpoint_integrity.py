"""Corrupted, tampered and non-finite checkpoints are refused with a CheckpointError naming the file and the
cause; the shipped checkpoints (written before checksums existed) still load; resume modes and run
directories; TensorBoard keeps every point across resumes."""

from __future__ import annotations

import json
import shutil
import struct
import time
import zipfile
from pathlib import Path

import pytest
import torch

from prism_rl.train.checkpoint import (
    CHECKSUM_KEY,
    CheckpointError,
    load_encoder,
    load_encoder_checkpoint,
    load_policy,
    load_policy_checkpoint,
    load_tensors,
    save_checkpoint,
)
from prism_rl.train.ppo import PolicyTrainer, check_run_dir, train
from prism_rl.validation import ConfigError
from test_policy_training import fake_env_factory, tiny_config

REPO = Path(__file__).resolve().parents[2]
SHIPPED = REPO / "docs" / "results" / "checkpoints"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A finished tiny run (2 updates, checkpoint after each)."""
    run_dir = tmp_path_factory.mktemp("run")
    train(tiny_config("height", total_frames=128), run_dir, env_factory=fake_env_factory)
    return run_dir


def _copy(run, tmp_path) -> Path:
    path = tmp_path / "final.pt"
    shutil.copy(run / "checkpoints" / "final.pt", path)
    return path


def _member_span(path: Path, suffix: str) -> tuple[int, int]:
    """Byte range of the (stored, uncompressed) zip member whose name ends with ``suffix``."""
    with zipfile.ZipFile(path) as z:
        info = next(i for i in z.infolist() if i.filename.endswith(suffix))
    raw = path.read_bytes()
    name_len, extra_len = struct.unpack("<HH", raw[info.header_offset + 26:info.header_offset + 30])
    start = info.header_offset + 30 + name_len + extra_len
    return start, start + info.compress_size


def _flip(path: Path, offset: int) -> None:
    raw = bytearray(path.read_bytes())
    raw[offset] ^= 0xFF
    path.write_bytes(bytes(raw))


def test_saved_checkpoints_carry_a_content_checksum(run):
    raw = torch.load(run / "checkpoints" / "final.pt", weights_only=True)
    assert isinstance(raw[CHECKSUM_KEY], str) and len(raw[CHECKSUM_KEY]) == 64
    assert CHECKSUM_KEY not in load_policy_checkpoint(run / "checkpoints" / "final.pt")


def test_flipped_weight_bytes_are_refused(run, tmp_path):
    path = _copy(run, tmp_path)
    with zipfile.ZipFile(path) as z:  # the largest tensor: a weight matrix
        biggest = max((i for i in z.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)
    start, end = _member_span(path, biggest.filename)
    _flip(path, (start + end) // 2)
    with pytest.raises(CheckpointError, match=rf"refusing to load {path}: content checksum mismatch"):
        load_policy_checkpoint(path)
    with pytest.raises(CheckpointError, match="content checksum mismatch"):
        load_policy(path)


def test_flipped_bytes_in_data_pkl_never_give_a_raw_error(run, tmp_path):
    """80 bytes spread over the pickle, each flipped in turn: a CheckpointError, or the same content."""
    original = load_policy_checkpoint(run / "checkpoints" / "final.pt")
    path = _copy(run, tmp_path)
    start, end = _member_span(path, "data.pkl")
    pristine = path.read_bytes()
    outcomes = {"refused": 0, "same": 0}
    for offset in range(start, end, max(1, (end - start) // 80)):
        path.write_bytes(pristine)
        _flip(path, offset)
        try:
            loaded = load_policy_checkpoint(path)
        except CheckpointError as err:
            assert str(path) in str(err)
            outcomes["refused"] += 1
        else:
            assert loaded["counters"] == original["counters"] and loaded["signature"] == original["signature"]
            outcomes["same"] += 1
    assert outcomes["refused"] > 0


@pytest.mark.parametrize("damage, cause", [
    (lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]), "not a plain-tensor checkpoint, or a corrupted one"),
    (lambda p: p.write_bytes(b""), "not a plain-tensor checkpoint, or a corrupted one"),
    (lambda p: p.unlink(), "no such file"),
])
def test_truncated_empty_or_missing_files_are_refused(run, tmp_path, damage, cause):
    path = _copy(run, tmp_path)
    damage(path)
    with pytest.raises(CheckpointError, match=rf"refusing to load {path}: {cause}"):
        load_policy_checkpoint(path)


def test_non_finite_weights_are_refused(run, tmp_path):
    payload = load_policy_checkpoint(run / "checkpoints" / "final.pt")
    payload["model"] = {k: torch.full_like(v, float("nan")) if v.is_floating_point() else v
                        for k, v in payload["model"].items()}
    path = save_checkpoint(tmp_path / "nan.pt", payload)  # a valid checksum: the content itself is bad
    with pytest.raises(CheckpointError, match=rf"refusing to load {path}: the policy weights hold non-finite values"):
        load_policy_checkpoint(path)
    # and so is evaluating it (it used to write records with exit 0)
    from prism_rl.eval.config import EvaluateConfig
    from prism_rl.eval.evaluate import evaluate

    cfg = EvaluateConfig.from_dict({"variant": "height", "checkpoint": str(path), "episodes": 2, "num_envs": 2,
                                    "env": {"setting": "train", "time_limit": 1.0}, "tensorboard": False})
    with pytest.raises(CheckpointError, match="non-finite"):
        evaluate(cfg, tmp_path / "job")
    assert not (tmp_path / "job").exists()


def test_weights_that_do_not_fit_their_network_are_refused(run, tmp_path):
    payload = load_policy_checkpoint(run / "checkpoints" / "final.pt")
    name = next(iter(payload["model"]))
    payload["model"][name] = torch.zeros(3)
    path = save_checkpoint(tmp_path / "shape.pt", payload)
    with pytest.raises(CheckpointError, match=rf"refusing to load {path}: the weights do not fit the network"):
        load_policy(path)


def test_resume_from_a_tampered_checkpoint_is_refused(run, tmp_path):
    run_dir = tmp_path / "r"
    shutil.copytree(run, run_dir)
    last = run_dir / "checkpoints" / "last.pt"
    start, end = _member_span(last, max(zipfile.ZipFile(last).namelist(), key=lambda n: zipfile.ZipFile(last)
                                        .getinfo(n).file_size))
    _flip(last, (start + end) // 2)
    with pytest.raises(CheckpointError, match="content checksum mismatch"):
        PolicyTrainer(tiny_config("height", resume=True, total_frames=192), run_dir, fake_env_factory)


@pytest.mark.parametrize("name", sorted(p.name for p in SHIPPED.glob("*_seed*.pt")))
def test_shipped_policy_checkpoints_still_load(name):
    raw = torch.load(SHIPPED / name, weights_only=True)
    assert CHECKSUM_KEY not in raw  # written before checksums: loaded without one, other checks apply
    net, payload = load_policy(SHIPPED / name)
    assert payload["signature"]["variant"] == name.split("_")[0]
    assert all(torch.isfinite(p).all() for p in net.parameters())


def test_shipped_encoder_still_loads_and_encoder_tampering_is_refused(tmp_path):
    encoder = load_encoder(SHIPPED / "encoder.pt")
    assert encoder.out_dim == 128
    ckpt = load_encoder_checkpoint(SHIPPED / "encoder.pt")
    resaved = save_checkpoint(tmp_path / "encoder.pt", ckpt)  # now with a checksum
    assert CHECKSUM_KEY in torch.load(resaved, weights_only=True)
    load_encoder(resaved)
    with zipfile.ZipFile(resaved) as z:
        biggest = max((i for i in z.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)
    start, end = _member_span(resaved, biggest.filename)
    _flip(resaved, (start + end) // 2)
    with pytest.raises(CheckpointError, match="content checksum mismatch"):
        load_encoder(resaved)
    ckpt["state_dict"] = {k: v * float("inf") if v.is_floating_point() else v for k, v in ckpt["state_dict"].items()}
    with pytest.raises(CheckpointError, match="the encoder weights hold non-finite values"):
        load_encoder(save_checkpoint(tmp_path / "inf.pt", ckpt))
    with pytest.raises(CheckpointError, match="not a prism-rl encoder checkpoint"):
        load_encoder(save_checkpoint(tmp_path / "other.pt", {"format": 99}))


def test_plain_tensor_files_round_trip_with_their_checksum(tmp_path):
    path = save_checkpoint(tmp_path / "emb.pt", {"z": torch.arange(6.0).reshape(2, 3), "labels": [1, 2]})
    loaded = load_tensors(path)
    assert torch.equal(loaded["z"], torch.arange(6.0).reshape(2, 3)) and loaded["labels"] == [1, 2]


# =============================================================================== resume modes
def test_resume_modes(tmp_path):
    with pytest.raises(ConfigError, match="resume='maybe' unknown; allowed: false, true, auto"):
        tiny_config("height", resume="maybe")
    with pytest.raises(FileNotFoundError, match="resume=true but there is no checkpoint to continue"):
        PolicyTrainer(tiny_config("height", resume=True), tmp_path / "new", fake_env_factory)
    assert not (tmp_path / "new").exists()
    train(tiny_config("height", resume="auto"), tmp_path / "auto", env_factory=fake_env_factory)  # fresh
    trainer = PolicyTrainer(tiny_config("height", resume="auto", total_frames=128), tmp_path / "auto", fake_env_factory)
    assert trainer.frames == 64  # continued
    trainer.close()


def test_resume_refuses_another_algorithm_or_world_and_allows_a_longer_run(tmp_path):
    train(tiny_config("height"), tmp_path, env_factory=fake_env_factory)
    lr = tiny_config("height").ppo.lr
    changed = tiny_config("height", resume=True, total_frames=128, ppo={"epochs": 2, "lr": lr * 2},
                          env={"setting": "more_crowded"})
    with pytest.raises(ConfigError, match=r"resume continues .*last.pt as it was trained, but this config differs in "
                                          r"env.setting='more_crowded' \(checkpoint: 'train'\), ppo.epochs=2 "
                                          r"\(checkpoint: 1\), ppo.lr=0.0006 \(checkpoint: 0.0003\): pass the "
                                          r"checkpoint's values"):
        check_run_dir(changed, tmp_path)
    with pytest.raises(ConfigError, match=r"seed=1 \(checkpoint: 0\)"):
        PolicyTrainer(tiny_config("height", resume=True, seed=1), tmp_path, fake_env_factory)
    # a longer budget, evaluation and logging settings may change
    trainer = PolicyTrainer(tiny_config("height", resume=True, total_frames=128, eval={"every": 1}), tmp_path,
                            fake_env_factory)
    assert trainer.frames == 64
    trainer.close()


def test_logs_of_a_run_without_checkpoint_are_not_mixed_into_a_new_run(tmp_path):
    (tmp_path / "tb").mkdir()
    (tmp_path / "metrics.jsonl").write_text('{"frames": 64}\n')
    with pytest.raises(FileExistsError, match="holds metrics.jsonl, tb of a run that stopped before its first"):
        PolicyTrainer(tiny_config("height"), tmp_path, fake_env_factory)
    # resume=auto starts that run afresh: its logs are replaced, never mixed in
    with PolicyTrainer(tiny_config("height", resume="auto"), tmp_path, fake_env_factory) as trainer:
        trainer.train()
    assert [json.loads(line)["frames"] for line in (tmp_path / "metrics.jsonl").read_text().splitlines()] == [64]


class _LaterClock:
    """``time`` as TensorBoard's event-file writer sees it, ``offset`` seconds ahead."""

    def __init__(self):
        self.offset = 0.0

    def time(self):
        return time.time() + self.offset

    def __getattr__(self, name):
        return getattr(time, name)


def test_tensorboard_keeps_every_point_across_resumes(tmp_path, monkeypatch):
    """A run killed after logging a step it had not checkpointed: on resume that step is replaced, and
    the checkpoint's own step (which the writer used to purge) is kept.

    TensorBoard reads a run's event files in name order: ``events.out.tfevents.<second>.<host>.<pid>.<n>``.
    A real resume is a new process started seconds later, so its file sorts last; three ``train()`` calls
    in one process within one second would sort by the counter ``n`` as text (``.10`` before ``.9``), so
    each call here gets its own later second."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.summary.writer import event_file_writer

    clock = _LaterClock()
    monkeypatch.setattr(event_file_writer, "time", clock)

    def cfg(frames, resume):
        return tiny_config("height", total_frames=frames, logger="tensorboard", run_name="tb", resume=resume)

    train(cfg(128, False), tmp_path, env_factory=fake_env_factory)        # steps 64, 128; checkpoint at 128
    saved = (tmp_path / "checkpoints" / "last.pt").read_bytes()
    clock.offset = 10.0
    train(cfg(192, True), tmp_path, env_factory=fake_env_factory)         # logs 192, checkpoints 192
    (tmp_path / "checkpoints" / "last.pt").write_bytes(saved)             # ... as if killed before that checkpoint
    clock.offset = 20.0
    train(cfg(256, True), tmp_path, env_factory=fake_env_factory)         # resumes at 128: 192 again, 256
    names = sorted(p.name for p in (tmp_path / "tb" / "tb").glob("events.out.tfevents.*"))
    assert len(names) == 3 and len({n.split(".")[3] for n in names}) == 3  # one file per call, each its second
    acc = EventAccumulator(str(tmp_path / "tb" / "tb"))
    acc.Reload()
    assert [e.step for e in acc.Scalars("train/lr")] == [64, 128, 192, 256]


# ======================================================================= shapes from the env spec
def test_policy_lidar_size_comes_from_the_env(tmp_path):
    from prism_rl.train.config import compose_config, resolve

    given = compose_config(["+env.lidar_rays=90"])
    assert resolve(given).policy.lidar_rays == 90 and given.policy.lidar_rays == 180  # the config is kept as given
    with pytest.raises(ConfigError, match=r"env.lidar_rays=10 is too few rays for the policy's LiDAR Conv1d stack"
                                          r" \(policy.lidar_kernels=\[10, 5, 5, 5\], policy.lidar_strides=\[2, 2, 2, 2\]\)"
                                          ": needs >= 66"):
        compose_config(["+env.lidar_rays=10"])
    with pytest.raises(ConfigError, match="policy.lidar_rays=90 differs from env.lidar_rays=180: the policy's LiDAR "
                                          "size is taken from the env"):
        compose_config(["policy.lidar_rays=90"])
    # the real env with 90 rays trains (it used to fail with a matmul shape error)
    cfg = compose_config(["+env.lidar_rays=90", "+env.time_limit=1.0", "ppo.num_envs=2", "ppo.rollout_steps=8",
                          "ppo.minibatches=1", "ppo.epochs=1", "total_frames=16", "eval.every=0", "logger=none",
                          "progress=false"])
    train(cfg, tmp_path / "r90")
    net, _ = load_policy(tmp_path / "r90" / "checkpoints" / "final.pt")
    assert net.config.lidar_rays == 90
    # and evaluating it with another LiDAR size is refused clearly
    from prism_rl.eval.config import EvaluateConfig
    from prism_rl.eval.evaluate import evaluate

    ev = EvaluateConfig.from_dict({"variant": "height", "checkpoint": str(tmp_path / "r90" / "checkpoints" / "final.pt"),
                                   "episodes": 2, "num_envs": 2, "tensorboard": False,
                                   "env": {"setting": "train", "lidar_rays": 180, "time_limit": 1.0}})
    with pytest.raises(ConfigError, match="env.lidar_rays=180 but the policy in checkpoint .* reads 90 LiDAR rays"):
        evaluate(ev, tmp_path / "job")


def test_a_fresh_run_that_fails_before_its_first_checkpoint_leaves_nothing(tmp_path):
    from test_policy_training import FakeCrowdEnv

    class Broken(FakeCrowdEnv):
        def _step(self, td):
            raise RuntimeError("simulator exploded")

    def factory(num_envs, seed, device, env_cfg):
        return Broken(num_envs=num_envs, seed=seed, device=device)

    run_dir = tmp_path / "run"
    with pytest.raises(RuntimeError, match="simulator exploded"):
        train(tiny_config("height", logger="tensorboard", run_name="broken"), run_dir, env_factory=factory)
    assert not run_dir.exists()
    train(tiny_config("height", logger="tensorboard", run_name="ok"), run_dir, env_factory=fake_env_factory)
    assert (run_dir / "checkpoints" / "final.pt").is_file()


def test_the_content_checksum_reads_values_not_strides():
    """A one-element tensor with an odd stride (what a flipped byte in data.pkl can give) or a transposed
    view hashes as its values: the checksum then tells a changed file from an intact one, never raises."""
    from prism_rl.io import content_sha256

    odd = torch.as_strided(torch.arange(300.0), (1,), (254,), 3)
    assert content_sha256({"w": odd}) == content_sha256({"w": torch.tensor([3.0])})
    x = torch.arange(12.0).reshape(3, 4)
    assert content_sha256({"w": x.t()}) == content_sha256({"w": x.t().contiguous()})
    assert content_sha256({"w": x.t()}) != content_sha256({"w": x})  # shape and order count
