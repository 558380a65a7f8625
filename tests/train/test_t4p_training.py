"""``prism-train-encoder model=t4p``: the T4P baseline trains through the phase-1 entry point without
stiffness labels, writes the files a Table 1 row has, and its checkpoint drives StyleEncoder and
``prism-train policy=prism``."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from test_encoder_training import T, synthetic_frames, synthetic_splits

from prism_rl import CONF_DIR
from prism_rl.data import InteractionFrames, save_dataset, split_by_episode
from prism_rl.models.t4p import T4PEncoder
from prism_rl.train.checkpoint import load_encoder, load_encoder_checkpoint
from prism_rl.train.encoder import CHECKPOINT_NAME, train
from prism_rl.train.encoder_config import config_from_dict

TINY_T4P = {"name": "t4p", "row": "t4p", "label": "T4P", "d_model": 16, "heads": 2, "layers": 1, "ffn_dim": 16,
            "embed_hidden": 16, "forecast_hidden": 16, "future_frames": 2, "ttt_steps": 2}


def t4p_config(tmp_path: Path, **kw):
    values = {
        "seed": 0, "epochs": 2, "batch_frames": 8, "progress": False, "out_dir": str(tmp_path / "run"),
        "data": {"history": T, "path": str(tmp_path / "data")},
        "model": dict(TINY_T4P),
        "schedule": {"warmup_steps": 2},
        "eval": {"rank_subset": 50, "batch_frames": 16},
        "log": {"every_steps": 1, "projector_samples": 20},
    }
    for k, v in kw.items():
        values[k] = {**values[k], **v} if isinstance(v, dict) and isinstance(values.get(k), dict) else v
    return config_from_dict(values)


def test_t4p_row_writes_what_a_table1_row_has(tmp_path: Path) -> None:
    summary = train(t4p_config(tmp_path), data=synthetic_splits())
    run = tmp_path / "run"
    for name in (CHECKPOINT_NAME, "metrics.json", "test_embeddings.pt"):
        assert (run / name).is_file(), name
    assert list((run / "tb").glob("**/events.out.tfevents.*"))
    on_disk = json.loads((run / "metrics.json").read_text())
    assert on_disk["row"] == "t4p" and on_disk["label"] == "T4P" and on_disk["model"] == "t4p"
    assert summary["test"] == pytest.approx(on_disk["test"])
    test = on_disk["test"]
    for key in ("probe_mae", "manifold_rank", "recon_ade", "forecast_ade", "loss/objective", "loss_ttt/objective",
                "probe_mae_no_ttt", "manifold_rank_no_ttt", "recon_ade_no_ttt"):
        assert math.isfinite(test[key]), key
    assert "stiffness_mae" not in test  # no regression head: T4P never sees mu
    assert 0.0 <= test["probe_mae"] <= 1.0 and -1.0 <= test["manifold_rank"] <= 1.0
    # test-time training lowers the pretext loss of the windows it adapts on
    assert test["loss_ttt/objective"] < test["loss/objective"]
    # the history / future halves average to the whole window's ADE (T_h = 4 and T_f = 2 frames)
    assert test["recon_ade"] == pytest.approx((4 * test["recon_ade_history"] + 2 * test["recon_ade_future"]) / 6)

    best = min(on_disk["val_history"], key=lambda h: h["loss/objective"])
    assert on_disk["best_epoch"] == best["epoch"]
    ckpt = load_encoder_checkpoint(run / CHECKPOINT_NAME)
    assert ckpt["model"] == "t4p" and ckpt["encoder_config"]["T"] == T and ckpt["epoch"] == best["epoch"]
    emb = torch.load(run / "test_embeddings.pt", weights_only=True)
    assert emb["z"].shape == (int(emb["index"].numel()), 16)

    encoder = load_encoder(run / CHECKPOINT_NAME)
    assert isinstance(encoder, T4PEncoder) and encoder.out_dim == 16 and not encoder.training
    assert all(not p.requires_grad for p in encoder.parameters())
    assert encoder.feature_scale[0] > encoder.feature_scale[1] > 0  # metres vs m/s of the train split


def test_training_never_reads_the_stiffness_labels(tmp_path: Path) -> None:
    """Same seed, labels scrambled in every split: the same weights come out."""
    splits = synthetic_splits()
    scrambled = {}
    for name, split in splits.items():
        frames = split.frames.clone()
        frames["stiffness"] = torch.rand(frames["stiffness"].shape, generator=torch.Generator().manual_seed(9))
        scrambled[name] = InteractionFrames(frames)
    cfg = t4p_config(tmp_path, log={"tensorboard": False})
    train(cfg, data=splits)
    first = load_encoder_checkpoint(tmp_path / "run" / CHECKPOINT_NAME)
    cfg2 = t4p_config(tmp_path, out_dir=str(tmp_path / "run2"), log={"tensorboard": False})
    train(cfg2, data=scrambled)
    second = load_encoder_checkpoint(tmp_path / "run2" / CHECKPOINT_NAME)
    assert first["epoch"] == second["epoch"]
    for k, v in first["state_dict"].items():
        assert torch.equal(v, second["state_dict"][k]), k


@pytest.mark.parametrize("model, error, message", [
    ({"mask_ratio": 1.0}, ValueError, r"mask_ratio=1.0 must be in \(0, 1\)"),
    ({"mask_ratio": 0.0}, ValueError, r"mask_ratio=0.0 must be in \(0, 1\)"),
    ({"future_frames": T}, ValueError, f"future_frames={T} must be < T={T}"),
    ({"name": "t5p"}, ValueError, "model.name='t5p' unknown; allowed: prism, t4p"),
    ({"dmodel": 8}, TypeError, r"unknown model=t4p option\(s\) \['dmodel'\]"),
    ({"name": "prism", "d_model": 8}, TypeError, "model=prism takes no option"),
])
def test_bad_model_config_fails_before_any_work(tmp_path: Path, model: dict, error, message: str) -> None:
    with pytest.raises(error, match=message):
        t4p_config(tmp_path, model=model)
    assert not (tmp_path / "run").exists()


def test_hydra_model_group_composes_and_rejects_unknown_models() -> None:
    from hydra import compose, initialize_config_dir
    from hydra.errors import ConfigCompositionException
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        conf = compose(config_name="train_encoder", overrides=["model=t4p"])
        prism = compose(config_name="train_encoder", overrides=["objective=rnc_reg"])
        with pytest.raises(ConfigCompositionException, match="model"):
            compose(config_name="train_encoder", overrides=["model=t5p"])
    cfg = config_from_dict(OmegaConf.to_container(conf, resolve=True))
    assert cfg.model["name"] == "t4p" and cfg.model["mask_ratio"] == 0.5
    assert OmegaConf.to_container(prism.model, resolve=True) == {"name": "prism", "row": "rnc_reg", "label": "RnC + Reg"}
    config_from_dict(OmegaConf.to_container(prism, resolve=True))


def test_hydra_entry_point_trains_t4p_into_its_own_row_directory(tmp_path: Path) -> None:
    frames = torch.cat([synthetic_frames(40, seed=5), synthetic_frames(40, seed=6, first_episode=100)])
    cfg = t4p_config(tmp_path)
    save_dataset(split_by_episode(frames, (0.6, 0.2, 0.2), seed=0), cfg.data, tmp_path / "data")
    overrides = [
        "model=t4p", f"data.path={tmp_path / 'data'}", f"data.history={T}", "epochs=1", "batch_frames=8",
        "progress=false", "eval.rank_subset=40", "eval.batch_frames=16", "log.projector_samples=0",
        *[f"model.{k}={v}" for k, v in TINY_T4P.items() if k not in ("name", "row", "label")],
        "seed=0", f"hydra.sweep.dir={tmp_path / 'sweep'}",
    ]
    result = subprocess.run([sys.executable, "-m", "prism_rl.train.encoder", "-m", *overrides],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    metrics = json.loads((tmp_path / "sweep" / "t4p_seed0" / "metrics.json").read_text())
    assert metrics["row"] == "t4p" and metrics["model"] == "t4p"


def test_t4p_checkpoint_drives_prism_transforms_and_the_prism_policy(tmp_path: Path) -> None:
    """``prism-train policy=prism encoder.checkpoint=<t4p checkpoint>``: StyleEncoder runs T4P
    (with its test-time training) inside the env, and the PPO update never changes it."""
    from test_policy_training import fake_env_factory
    from test_policy_training import tiny_config as policy_config

    from prism_rl import keys
    from prism_rl.train.ppo import PolicyTrainer

    train(t4p_config(tmp_path, epochs=1, log={"tensorboard": False}), data=synthetic_splits(24, 12))
    ckpt = tmp_path / "run" / CHECKPOINT_NAME
    cfg = policy_config("prism", encoder={"checkpoint": str(ckpt), "untrained": False},
                        prism={"every": 2}, total_frames=64)
    trainer = PolicyTrainer(cfg, tmp_path / "policy", fake_env_factory)
    try:
        assert isinstance(trainer.encoder, T4PEncoder)
        assert trainer.net.config.style_dim == TINY_T4P["d_model"]
        before = {k: v.clone() for k, v in trainer.encoder.state_dict().items()}
        td = trainer.env.rollout(T + 3, break_when_any_done=False)
        z = td["next", keys.PRISM_Z]
        assert torch.isfinite(z).all() and z[:, -1].abs().sum() > 0
        metrics = trainer.train()
    finally:
        trainer.close()
    assert metrics["frames"] == 64
    for k, v in trainer.encoder.state_dict().items():
        assert torch.equal(v, before[k]), k
