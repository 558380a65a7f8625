"""prism-train-encoder on small synthetic frames: loop, checkpoint, metrics, Hydra rows."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from prism_rl import CONF_DIR
from prism_rl.data import InteractionFrames, save_dataset, split_by_episode
from prism_rl.models import StandardizedEncoder
from prism_rl.train.checkpoint import load_encoder, load_encoder_checkpoint
from prism_rl.train.encoder import CHECKPOINT_NAME, make_scheduler, train
from prism_rl.train.encoder_config import (
    OBJECTIVE_ROWS,
    EncoderTrainConfig,
    ScheduleConfig,
    config_from_dict,
)

TINY_ENCODER = dict(d_model=16, heads=2, layers=1, D=8, dropout=0.0, ffn_dim=16, head_hidden=16,
                    decoder_hidden=16, regressor_hidden=8)
T = 6


def synthetic_frames(frames: int, agents: int = 5, seed: int = 0, first_episode: int = 0) -> TensorDict:
    """Walkers along +x whose speed grows with mu (0.2 + 0.6 mu): z can learn mu from motion."""
    g = torch.Generator().manual_seed(seed)
    mu = torch.rand(frames, agents, generator=g)
    mu[:, 0] = float("nan")  # robot slot
    speed = 0.2 + 0.6 * mu.nan_to_num(0.5)
    vel = torch.stack([speed, torch.zeros_like(speed)], -1)
    start = torch.randn(frames, agents, 2, generator=g)
    time = torch.arange(T) * 0.1
    pos = start[:, :, None] + vel[:, :, None] * time[None, None, :, None]
    history = torch.cat([pos, vel[:, :, None].expand(frames, agents, T, 2)], -1)
    mask = torch.ones(frames, agents, T, dtype=torch.bool)
    mask[::3, -1] = False  # some padding slots
    target = mask.all(-1).clone()
    target[:, 0] = False
    return TensorDict(
        {"history": history, "history_mask": mask, "stiffness": torch.where(mask.all(-1), mu, float("nan")),
         "target": target, "episode": first_episode + torch.arange(frames) // 4,
         "step": torch.zeros(frames, dtype=torch.long)},
        batch_size=[frames],
    )


def synthetic_splits(n_train: int = 48, n_eval: int = 24) -> dict[str, InteractionFrames]:
    return {
        "train": InteractionFrames(synthetic_frames(n_train, seed=1)),
        "val": InteractionFrames(synthetic_frames(n_eval, seed=2, first_episode=1000)),
        "test": InteractionFrames(synthetic_frames(n_eval, seed=3, first_episode=2000)),
    }


def tiny_config(tmp_path: Path, row: str = "full", **kw) -> EncoderTrainConfig:
    cfg = config_from_dict({
        "seed": 0, "epochs": 2, "batch_frames": 8, "progress": False, "out_dir": str(tmp_path / "run"),
        "data": {"history": T, "path": str(tmp_path / "data")},
        "encoder": TINY_ENCODER,
        "objective": _row(row),
        "schedule": {"warmup_steps": 2},
        "eval": {"rank_subset": 50, "batch_frames": 16},
        "log": {"every_steps": 1, "projector_samples": 20},
        **kw,
    })
    return cfg


def _row(name: str) -> dict:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        conf = compose(config_name="train_encoder", overrides=[f"objective={name}"])
    return OmegaConf.to_container(conf.objective, resolve=True)


def test_train_writes_checkpoint_metrics_and_tensorboard(tmp_path: Path) -> None:
    cfg = tiny_config(tmp_path)
    data = synthetic_splits()
    summary = train(cfg, data=data)
    run = tmp_path / "run"
    for name in (CHECKPOINT_NAME, "metrics.json", "test_embeddings.pt"):
        assert (run / name).is_file(), name
    assert list((run / "tb").glob("**/events.out.tfevents.*"))
    assert not list(run.glob(".*.tmp"))  # atomic writes leave no temporary file behind

    on_disk = json.loads((run / "metrics.json").read_text())
    assert on_disk["row"] == "full" and on_disk["seed"] == 0
    test = on_disk["test"]
    for key in ("stiffness_mae", "probe_mae", "manifold_rank", "recon_ade", "loss/objective", "loss/rnc"):
        assert math.isfinite(test[key]), key
    assert 0.0 <= test["stiffness_mae"] <= 1.0 and 0.0 <= test["probe_mae"] <= 1.0
    assert -1.0 <= test["manifold_rank"] <= 1.0
    assert summary["test"] == pytest.approx(test)

    # best checkpoint = lowest validation objective
    hist = on_disk["val_history"]
    assert len(hist) == 2
    best = min(hist, key=lambda h: h["loss/objective"])
    assert on_disk["best_epoch"] == best["epoch"]

    ckpt = torch.load(run / CHECKPOINT_NAME, weights_only=True)
    assert ckpt["epoch"] == best["epoch"]
    assert ckpt["encoder_config"]["T"] == T and ckpt["encoder_config"]["D"] == 8
    assert ckpt["train_config"]["objective"]["name"] == "full"

    # the loaded encoder is frozen and reproduces the saved test embeddings
    enc = load_encoder(run / CHECKPOINT_NAME)
    assert not enc.training and all(not p.requires_grad for p in enc.parameters())
    emb = torch.load(run / "test_embeddings.pt", weights_only=True)
    frames = data["test"].frames
    with torch.no_grad():
        z = enc(frames["history"], frames["history_mask"])[frames["target"]]
    torch.testing.assert_close(z[emb["index"]], emb["z"], rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(frames["stiffness"][frames["target"]][emb["index"]], emb["mu"])


def test_rows_without_heads_still_report_probe_metrics(tmp_path: Path) -> None:
    summary = train(tiny_config(tmp_path, row="rnc_only", epochs=1), data=synthetic_splits())
    test = summary["test"]
    assert "loss/recon" in test and "loss/reg" in test  # probe heads were fitted
    assert math.isfinite(test["stiffness_mae"]) and math.isfinite(test["recon_ade"])
    assert test["loss/objective"] == pytest.approx(test["loss/rnc"])  # probes are not in the objective


def test_full_row_learns_mu_from_motion(tmp_path: Path) -> None:
    cfg = tiny_config(tmp_path, epochs=6, optim={"lr": 3e-3})
    summary = train(cfg, data=synthetic_splits(n_train=96))
    test = summary["test"]
    # walkers' speed encodes mu: the embedding must order by it and beat the constant predictor
    assert test["manifold_rank"] > 0.5
    assert test["probe_mae"] < 0.1  # E|U - 0.5| = 0.25 for a constant guess


@pytest.mark.parametrize("row", OBJECTIVE_ROWS)
def test_each_table1_row_composes(row: str) -> None:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        conf = compose(config_name="train_encoder", overrides=[f"objective={row}"])
    values = OmegaConf.to_container(conf, resolve=True)
    cfg = config_from_dict(values)
    assert cfg.objective.name == row
    enabled = {t for t in ("recon", "rnc", "reg") if cfg.objective.enabled(t)}
    expected = {"full": {"recon", "rnc", "reg"}}.get(row, set(row.replace("_only", "").split("_")))
    assert enabled == expected
    loss_cfg = cfg.objective.loss_config()
    # lambda_Recon 5 on the MSE in metres (docs/table1: the paper's 1.0 is on an unstated scale)
    assert (loss_cfg.recon_weight, loss_cfg.rnc_weight, loss_cfg.reg_weight, loss_cfg.temperature) == (5.0, 1.0, 0.1, 2.0)


def test_config_errors_name_the_field(tmp_path: Path) -> None:
    with pytest.raises(TypeError, match="unknown optim option\\(s\\) \\['lr_max'\\]"):
        config_from_dict({"optim": {"lr_max": 1.0}})
    with pytest.raises(ValueError, match="schedule.name='step' unknown; allowed: cosine, linear, constant"):
        config_from_dict({"schedule": {"name": "step"}})
    with pytest.raises(ValueError, match="encoder.T=10 must equal data.history=30"):
        config_from_dict({"encoder": {"T": 10}})
    with pytest.raises(TypeError, match="unknown data option"):
        config_from_dict({"data": {"samples": 3}})
    with pytest.raises(ValueError, match="recon_units='metres' unknown; allowed: raw, standardized"):
        config_from_dict({"recon_units": "metres"})
    with pytest.raises(ValueError, match="objective.recon_weight=nan must be finite"):
        config_from_dict({"objective": {"recon_weight": float("nan")}})
    with pytest.raises(ValueError, match=r"optim.betas=\(0.9, 1.5\) must be two numbers in \[0, 1\)"):
        config_from_dict({"optim": {"betas": [0.9, 1.5]}})
    with pytest.raises(ValueError, match="data.env.dt=inf must be finite"):
        config_from_dict({"data": {"env": {"dt": float("inf")}}})


@pytest.mark.parametrize("units", ["raw", "standardized"])
def test_recon_term_compares_histories_in_the_chosen_units(units: str) -> None:
    from prism_rl.models import PrismEncoder
    from prism_rl.objectives import PrismLoss, PrismLossConfig
    from prism_rl.train.encoder import forward_batch

    torch.manual_seed(0)
    batch = synthetic_frames(8)
    mean, std = torch.tensor([1.0, -2.0, 0.5, 0.0]), torch.tensor([3.0, 2.0, 0.5, 0.25])
    enc = StandardizedEncoder(PrismEncoder(T=T, **TINY_ENCODER), mean, std).eval()
    loss = PrismLoss(PrismLossConfig(use_rnc=False, use_reg=False))
    with torch.no_grad():
        _, terms, out = forward_batch(enc, loss, batch, units)
    target = batch["history"][batch["target"]]
    recon = enc.reconstruct(out["z"])  # metres / m/s
    torch.testing.assert_close(out["recon"], recon)
    if units == "raw":  # the paper's ||X - X_hat||^2 in metres and m/s
        expected = ((recon - target) ** 2).mean()
    else:
        expected = (((recon - target) / std) ** 2).mean()
    torch.testing.assert_close(terms["recon"], expected)


def test_scheduler_warmup_then_cosine_to_floor() -> None:
    p = torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.SGD([p], lr=1.0)
    sched = make_scheduler(opt, ScheduleConfig(name="cosine", warmup_steps=4, min_lr_ratio=0.1), total_steps=20)
    lrs = []
    for _ in range(20):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert lrs[:4] == pytest.approx([0.25, 0.5, 0.75, 1.0])
    assert lrs[-1] == pytest.approx(0.1)
    assert all(a >= b for a, b in zip(lrs[3:], lrs[4:]))


def test_hydra_entry_point_trains_from_disk(tmp_path: Path) -> None:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from prism_rl.data.interactions import config_from_dict as data_config

    overrides = [
        f"data.path={tmp_path / 'data'}", f"data.history={T}", "epochs=1", "batch_frames=8", "progress=false",
        "eval.rank_subset=40", "eval.batch_frames=16", "log.projector_samples=0", "objective=recon_rnc",
        *[f"encoder.{k}={v}" for k, v in TINY_ENCODER.items()], f"hydra.run.dir={tmp_path / 'run'}",
    ]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        conf = compose(config_name="train_encoder", overrides=[o for o in overrides if not o.startswith("hydra.")])
    data_values = OmegaConf.to_container(conf.data, resolve=True)
    data_values.pop("build_if_missing")
    data_values.pop("overwrite")
    frames = torch.cat([synthetic_frames(40, seed=5), synthetic_frames(40, seed=6, first_episode=100)])
    save_dataset(split_by_episode(frames, (0.6, 0.2, 0.2), seed=0), data_config(data_values), tmp_path / "data")

    result = subprocess.run([sys.executable, "-m", "prism_rl.train.encoder", *overrides],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["row"] == "recon_rnc"
    load_encoder_checkpoint(tmp_path / "run" / CHECKPOINT_NAME)


def test_standardized_encoder_roundtrip_and_signature() -> None:
    from prism_rl.models import PrismEncoder
    from prism_rl.train.encoder import feature_statistics

    torch.manual_seed(0)
    inner = PrismEncoder(T=T, **TINY_ENCODER).eval()
    data = InteractionFrames(synthetic_frames(10))
    mean, std = feature_statistics(data)
    valid = data.frames["history"][data.frames["history_mask"]].double()
    torch.testing.assert_close(mean, valid.mean(0).float())
    torch.testing.assert_close(std, valid.std(0).float())
    enc = StandardizedEncoder(inner, mean, std).eval()
    assert (enc.out_dim, enc.T) == (8, T)
    h, m = data.frames["history"], data.frames["history_mask"]
    with torch.no_grad():
        torch.testing.assert_close(enc(h, m), inner((h - mean) / std, m))
        z = enc(h, m)
        torch.testing.assert_close(enc.reconstruct(z), inner.reconstruct(z) * std + mean)
        torch.testing.assert_close(enc.regress(z), inner.regress(z))
    with pytest.raises(ValueError, match="std must be > 0"):
        StandardizedEncoder(inner, mean, torch.zeros(4))
    with pytest.raises(ValueError, match="mean and std must be \\[4\\]"):
        StandardizedEncoder(inner, torch.zeros(3), std)


def test_checkpoint_drives_prism_transforms_on_crowdnav(tmp_path: Path) -> None:
    """The best checkpoint is directly usable by StyleEncoder on the real env."""
    from torchrl.envs import TransformedEnv

    from prism_rl import keys
    from prism_rl.envs import CrowdNavEnv
    from prism_rl.transforms import prism_transforms

    cfg = tiny_config(tmp_path, epochs=1, log={"tensorboard": False})
    train(cfg, data=synthetic_splits(24, 12))
    encoder = load_encoder(tmp_path / "run" / CHECKPOINT_NAME)
    env = TransformedEnv(CrowdNavEnv(num_envs=2, seed=0), prism_transforms(encoder, every=2))
    try:
        td = env.rollout(T + 3, break_when_any_done=False)
    finally:
        env.close()
    z = td["next", keys.PRISM_Z]
    assert z.shape == (2, T + 3, 15, 8)
    assert torch.isfinite(z).all()
    assert z[:, -1].abs().sum() > 0  # estimates were taken once T frames existed


def test_retest_checkpoint_reproduces_the_test_metrics_of_a_lost_run(tmp_path: Path) -> None:
    from prism_rl.eval.table1 import aggregate

    data = synthetic_splits()
    trained = train(tiny_config(tmp_path / "a"), data=data)
    ckpt = tmp_path / "a" / "run" / CHECKPOINT_NAME
    kept = tmp_path / "kept.pt"
    kept.write_bytes(ckpt.read_bytes())  # the run directory is lost, the checkpoint kept
    # where the dataset lives and progress bars are not part of the config that must match
    again = train(tiny_config(tmp_path / "b", retest_checkpoint=str(kept),
                              data={"history": T, "path": str(tmp_path / "elsewhere"), "progress": False}), data=data)
    run = tmp_path / "b" / "run"
    on_disk = json.loads((run / "metrics.json").read_text())
    assert on_disk["test"] == pytest.approx(trained["test"])  # same weights, same data, same metrics
    assert on_disk["retested_from"] == str(kept) and on_disk["best_epoch"] == trained["best_epoch"]
    assert on_disk["val_history"] == [] and on_disk["seconds"]["train"] is None
    torch.testing.assert_close(torch.load(run / CHECKPOINT_NAME, weights_only=True)["state_dict"],
                               torch.load(ckpt, weights_only=True)["state_dict"])
    # Table 1's training time counts the trained run only
    table = aggregate([{**trained, "seed": 0}, {**on_disk, "seed": 1}])
    assert table[0]["seeds"] == [0, 1]
    assert table[0]["train_minutes"] == pytest.approx(trained["seconds"]["total"] / 60.0)


@pytest.mark.parametrize("override, field", [({"seed": 1}, "seed"), ({"objective": _row("rnc_only")}, "objective"),
                                             ({"data": {"history": T, "path": "x", "num_samples": 7}}, "data.num_samples")])
def test_retest_refuses_a_checkpoint_of_another_config(tmp_path: Path, override, field) -> None:
    train(tiny_config(tmp_path / "a", epochs=1), data=synthetic_splits())
    ckpt = tmp_path / "a" / "run" / CHECKPOINT_NAME
    cfg = tiny_config(tmp_path / "b", epochs=1, retest_checkpoint=str(ckpt), **override)
    with pytest.raises(ValueError, match=rf"retest_checkpoint=.* was trained with another config \({field}: checkpoint"):
        train(cfg, data=synthetic_splits())
    assert not (tmp_path / "b" / "run").exists()  # refused before any work
