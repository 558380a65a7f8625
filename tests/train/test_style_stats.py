"""The statistics of z an encoder checkpoint carries (``prism-rl encoder-stats``, written by
``prism-train-encoder``) and the policy that standardises z with them (``policy.input_scaling=standard``)."""

from __future__ import annotations

import pytest
import torch

from prism_rl.cli import main as cli_main
from prism_rl.data.interactions import save_dataset
from prism_rl.train.checkpoint import load_encoder, load_encoder_checkpoint, save_checkpoint
from prism_rl.train.encoder import train
from prism_rl.train.ppo import PolicyTrainer
from prism_rl.train.style_stats import STYLE_KEYS, add_style_statistics, style_statistics
from prism_rl.validation import ConfigError

from tests.train.test_encoder_training import synthetic_splits, tiny_config
from tests.train.test_policy_training import fake_env_factory, tiny_config as tiny_policy_config


def _z_of_targets(encoder, frames) -> torch.Tensor:
    with torch.no_grad():
        td = frames.frames
        return encoder(td["history"], td["history_mask"])[td["target"]]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny encoder trained on synthetic splits, saved with them as its dataset."""
    tmp = tmp_path_factory.mktemp("enc")
    cfg = tiny_config(tmp)
    data = synthetic_splits()
    train(cfg, data=data)
    save_dataset({k: v.frames for k, v in data.items()}, cfg.data, cfg.data.path)
    return tmp / "run" / "checkpoint_best.pt", data


def test_training_writes_the_statistics_of_the_training_split(trained):
    path, data = trained
    ckpt = load_encoder_checkpoint(path)
    z = _z_of_targets(load_encoder(path), data["train"])
    torch.testing.assert_close(torch.tensor(ckpt["style_mean"]), z.mean(0), rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(torch.tensor(ckpt["style_std"]), z.std(0), rtol=1e-4, atol=1e-5)
    assert ckpt["style_stats"]["split"] == "train" and ckpt["style_stats"]["targets"] == z.shape[0]


def test_encoder_stats_adds_them_to_a_checkpoint_without(trained, tmp_path, capsys):
    path, data = trained
    bare = {k: v for k, v in load_encoder_checkpoint(path).items() if k not in (*STYLE_KEYS, "style_stats")}
    save_checkpoint(tmp_path / "bare.pt", bare)
    with pytest.raises(SystemExit) as exit_:
        cli_main(["encoder-stats", str(tmp_path / "bare.pt")])
    assert exit_.value.code == 0
    added = load_encoder_checkpoint(tmp_path / "bare.pt")
    original = load_encoder_checkpoint(path)
    for k in STYLE_KEYS:
        assert added[k] == pytest.approx(original[k], rel=1e-5, abs=1e-6)
    assert all(torch.equal(added["state_dict"][k], v) for k, v in original["state_dict"].items())  # weights kept
    # a second call refuses to replace them; --out never overwrites; a missing dataset says how to build it
    with pytest.raises(FileExistsError, match="already has style statistics.*--force"):
        add_style_statistics(tmp_path / "bare.pt")
    with pytest.raises(FileExistsError, match="--out .* exists"):
        add_style_statistics(path, out=tmp_path / "bare.pt", force=True)
    with pytest.raises(FileNotFoundError, match="does not exist: rebuild it with prism-build-interactions"):
        add_style_statistics(tmp_path / "bare.pt", dataset=tmp_path / "nowhere", force=True)
    with pytest.raises(SystemExit) as exit_:
        cli_main(["encoder-stats", str(tmp_path / "bare.pt")])
    assert exit_.value.code == 2 and "prism-rl encoder-stats: error:" in capsys.readouterr().err


def test_style_statistics_refuse_a_split_without_targets(trained):
    _, data = trained
    frames = data["train"]
    empty = type(frames)(frames.frames[:1].clone())
    empty.frames["target"][:] = False
    with pytest.raises(ValueError, match=">= 2 target windows"):
        style_statistics(load_encoder(trained[0]), empty)


def test_policy_standardises_z_with_the_checkpoints_statistics(trained, tmp_path):
    path, _ = trained
    over = dict(policy={"variant": "prism", "input_scaling": "standard"},
                encoder={"checkpoint": str(path), "untrained": False})
    cfg = tiny_policy_config("prism", **over)
    trainer = PolicyTrainer(cfg, tmp_path / "run", fake_env_factory)
    ckpt = load_encoder_checkpoint(path)
    assert trainer.net.embedding.style_mean.tolist() == pytest.approx(ckpt["style_mean"])
    assert trainer.net.embedding.style_std.tolist() == pytest.approx(ckpt["style_std"])
    trainer.train()
    trainer.close()
    saved = torch.load(tmp_path / "run" / "checkpoints" / "last.pt", weights_only=True)["model"]
    key = next(k for k in saved if k.endswith("style_std"))
    assert saved[key].tolist() == pytest.approx(ckpt["style_std"])  # evaluation reads them from the policy


def test_standard_scaling_needs_an_encoder_with_statistics(trained, tmp_path):
    path, _ = trained
    bare = {k: v for k, v in load_encoder_checkpoint(path).items() if k not in (*STYLE_KEYS, "style_stats")}
    save_checkpoint(tmp_path / "bare.pt", bare)
    with pytest.raises(ConfigError, match=r"policy.input_scaling.*no style statistics.*prism-rl encoder-stats"):
        tiny_policy_config("prism", policy={"variant": "prism", "input_scaling": "standard"},
                           encoder={"checkpoint": str(tmp_path / "bare.pt"), "untrained": False})
    # without standard scaling the same checkpoint is fine
    tiny_policy_config("prism", encoder={"checkpoint": str(tmp_path / "bare.pt"), "untrained": False})
