"""Every check that reads a file runs in the pre-flight (``<command>: error:``, exit 2, nothing
written); what the machine refuses (no CUDA, a full disk, a file-size limit) is one line in the job."""

from __future__ import annotations

import errno
import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.test_bad_inputs import _refused

REPO = Path(__file__).resolve().parents[1]
PUBLISHED = REPO / "docs" / "results" / "checkpoints"


needs_published = pytest.mark.skipif(not (PUBLISHED / "height_seed0.pt").is_file(),
                                     reason="the published checkpoints are not in this checkout")


@needs_published
@pytest.mark.parametrize("overrides, message", [
    (["variant=prism", "seed=0", f"checkpoint={PUBLISHED / 'height_seed0.pt'}"],
     f"variant=prism but checkpoint {PUBLISHED / 'height_seed0.pt'} holds a 'height' policy"),
    (["variant=height", "seed=1", f"checkpoint={PUBLISHED / 'height_seed0.pt'}"],
     f"seed=1 but checkpoint {PUBLISHED / 'height_seed0.pt'} was trained with seed=0"),
    (["variant=prism", "seed=0", f"checkpoint={PUBLISHED / 'prism_seed0.pt'}",
      f"encoder_checkpoint={REPO / 'docs' / 'results_paper' / 'checkpoints' / 'encoder.pt'}"],
     f"checkpoint {PUBLISHED / 'prism_seed0.pt'} was trained with encoder weights sha256"),
], ids=["variant", "seed", "encoder"])
def test_prism_eval_refuses_a_checkpoint_that_does_not_fit_before_writing(overrides, message, tmp_path, capsys):
    from prism_rl.eval.cli import eval_main

    err = _refused(eval_main, [*overrides, "episodes=2", f"outputs={tmp_path / 'out'}"], tmp_path, capsys)
    assert "prism-eval: error: " in err and message in err, err


def _tiny_run(tmp_path: Path, **over) -> Path:
    """A finished tiny run (fake env) under ``tmp_path / 'run'``; returns its directory."""
    sys.path.insert(0, str(REPO / "tests" / "train"))
    from test_policy_training import fake_env_factory, tiny_config

    from prism_rl.train.ppo import train

    run = tmp_path / "run"
    train(tiny_config("height", **over), run, env_factory=fake_env_factory)
    return run


def test_prism_train_resume_with_a_corrupt_last_checkpoint_is_refused_before_writing(tmp_path, capsys):
    from prism_rl.train.ppo import main

    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    last = run / "checkpoints" / "last.pt"
    last.write_bytes(b"PK\x03\x04 half a zip file")
    err = _refused(main, [f"hydra.run.dir={run}", "resume=true"], tmp_path, capsys)
    assert f"prism-train: error: refusing to load {last}: not a plain-tensor checkpoint" in err


@pytest.mark.parametrize("content, message", [
    (b"garbage", "not a plain-tensor checkpoint"),
    (None, "not a prism-rl encoder checkpoint"),
], ids=["corrupt", "a policy checkpoint"])
def test_prism_train_refuses_a_bad_encoder_before_writing(content, message, tmp_path, capsys):
    from prism_rl.train.ppo import main

    encoder = tmp_path / "encoder.pt"
    if content is None:
        if not (PUBLISHED / "height_seed0.pt").is_file():
            pytest.skip("the published checkpoints are not in this checkout")
        encoder.write_bytes((PUBLISHED / "height_seed0.pt").read_bytes())
    else:
        encoder.write_bytes(content)
    err = _refused(main, ["policy=prism", f"encoder.checkpoint={encoder}", f"hydra.run.dir={tmp_path / 'run'}"],
                   tmp_path, capsys)
    assert f"prism-train: error: refusing to load {encoder}: {message}" in err


def test_prism_train_encoder_refuses_a_damaged_dataset_before_writing(tmp_path, capsys):
    from prism_rl.data.interactions import InteractionDataConfig, generate_frames, save_dataset, split_by_episode
    from prism_rl.train.encoder import main

    cfg = InteractionDataConfig(num_samples=120, num_envs=3, seed=7, progress=False, history=30, stride=10,
                                path=str(tmp_path / "data")).validate()
    path = save_dataset(split_by_episode(generate_frames(cfg), cfg.split, cfg.seed), cfg, cfg.path)
    history = path / "val" / "history.memmap"
    raw = bytearray(history.read_bytes())
    raw[len(raw) // 2] ^= 0xFF  # one value changed inside a memory-mapped split
    history.write_bytes(bytes(raw))
    argv = [f"data.path={path}", "data.num_samples=120", "data.num_envs=3", "data.seed=7", "data.stride=10",
            f"hydra.run.dir={tmp_path / 'out'}"]
    err = _refused(main, argv, tmp_path, capsys)
    assert f"prism-train-encoder: error: dataset {path}: split 'val' does not match its content checksum" in err, err
    (path / "train" / "target.memmap").unlink()
    err = _refused(main, argv, tmp_path, capsys)
    assert f"prism-train-encoder: error: dataset {path}: split 'train' " in err, err  # unreadable or mismatched


def test_a_full_disk_is_one_error_naming_the_file_and_the_last_checkpoint_is_kept(tmp_path, monkeypatch):
    import os

    sys.path.insert(0, str(REPO / "tests" / "train"))
    from test_policy_training import fake_env_factory, tiny_config

    import prism_rl.io
    from prism_rl.io import DiskWriteError
    from prism_rl.train.checkpoint import load_policy_checkpoint
    from prism_rl.train.ppo import PolicyTrainer

    run = tmp_path / "run"
    trainer = PolicyTrainer(tiny_config("height", total_frames=256), run, fake_env_factory)

    def full(*args):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def fill_disk(t):
        if t.updates == 2:  # after the checkpoint of update 2
            monkeypatch.setattr(prism_rl.io.os, "fsync", full)

    trainer.minibatch_hooks.append(fill_disk)
    last = run / "checkpoints" / "last.pt"
    with pytest.raises(DiskWriteError, match=f"cannot write {last} .*: No space left on device "
                                             r"\(its previous version is kept\)"):
        trainer.train()
    trainer.close()
    monkeypatch.undo()
    assert load_policy_checkpoint(last)["counters"]["updates"] == 2  # the last good checkpoint
    assert not list(run.rglob("*.tmp-*"))


_FSIZE = """
import resource, sys
resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))
from prism_rl.train.ppo import main
main(sys.argv[1:])
"""


@pytest.mark.skipif(sys.platform != "linux", reason="RLIMIT_FSIZE")
def test_a_file_size_limit_is_one_line_from_prism_train(tmp_path):
    run = tmp_path / "run"
    argv = ["ppo.num_envs=2", "ppo.rollout_steps=8", "ppo.minibatches=1", "ppo.epochs=1", "total_frames=16",
            "eval.every=0", "logger=none", "progress=false", f"hydra.run.dir={run}"]
    proc = subprocess.run([sys.executable, "-c", _FSIZE, *argv], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert f"prism-train: error: cannot write {run / 'checkpoints' / 'last.pt'}" in proc.stderr
    assert "File too large (nothing was written there)" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not run.exists()  # a run without checkpoint leaves nothing behind
