"""``prism-train-encoder model=t4p``: the T4P baseline of Table 1, trained self-supervised.

:class:`~prism_rl.models.t4p.T4PEncoder` is pre-trained on the same interaction dataset as the
PRISM rows, through the same entry point and :class:`~prism_rl.train.encoder.EncoderTrainConfig`
(seed, epochs, ``batch_frames``, data, optimiser, schedule, evaluation, logging); its sizes and
pretext settings are the ``model:`` group (``conf/model/t4p.yaml``, :class:`T4PConfig`). The
objective, ``encoder``, ``standardize_inputs`` and ``recon_units`` sections are PRISM's and are not
read. Stiffness labels are never used in training or checkpoint selection: the loss is T4P's
pretext loss (forecast + masked-actor reconstruction) and the checkpoint kept is the one with the
lowest validation :meth:`~prism_rl.models.t4p.T4PEncoder.window_loss`.

Test metrics are those of the PRISM rows, on the representation as handed downstream (test-time
adapted actor tokens, :meth:`T4PEncoder.forward`): the linear-probe stiffness MAE (the same ridge
probe, fitted on train ``z``), Manifold Rank rho on the same fixed test subset, and the
reconstruction ADE of T4P's own reconstruction of the target's window
(:meth:`T4PEncoder.reconstruct_window`: its 2 s history from the scene with every history
hidden, its last 1 s with every future hidden). Every metric is also given without test-time
training (``*_no_ttt``). There is no regression head, so ``stiffness_mae`` (head) is absent.

Outputs in the run directory are those of a PRISM row: ``checkpoint_best.pt`` (with
``"model": "t4p"``; :func:`prism_rl.train.encoder.load_encoder` returns the frozen
``T4PEncoder``, which ``StyleEncoder`` and ``prism-train policy=prism encoder.checkpoint=...``
take as they take PRISM's), ``metrics.json``, ``test_embeddings.pt`` and ``tb/``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import torch

from prism_rl.data.interactions import InteractionFrames
from prism_rl.hparams import flatten_hparams
from prism_rl.io import atomic_write_json
from prism_rl.metrics import evaluation_subset, linear_probe_mae, manifold_rank, reconstruction_ade
from prism_rl.models.t4p import T4PConfig, T4PEncoder

__all__ = ["MODEL_KEYS", "T4PConfig", "encoder_from_checkpoint", "model_config", "train_t4p"]

#: keys of the ``model:`` group that are not :class:`T4PConfig` fields
MODEL_KEYS = ("name", "row", "label")


def model_config(model: dict[str, Any], history: int) -> T4PConfig:
    """:class:`T4PConfig` from the ``model:`` group (``T`` is ``data.history``); unknown keys
    raise ``TypeError`` naming the valid ones, bad values ``ValueError`` (before any work)."""
    values = {k: v for k, v in model.items() if k not in MODEL_KEYS}
    names = {f.name for f in dataclasses.fields(T4PConfig)} - {"T"}
    unknown = sorted(set(values) - names)
    if unknown:
        raise TypeError(f"unknown model=t4p option(s) {unknown}; valid options: {', '.join(sorted(names))}")
    return T4PConfig(**values, T=history)


def encoder_from_checkpoint(ckpt: dict[str, Any], map_location: str | torch.device = "cpu") -> T4PEncoder:
    """The frozen :class:`T4PEncoder` (``eval()``, ``requires_grad=False``) of a loaded checkpoint."""
    encoder = T4PEncoder(T4PConfig(**ckpt["encoder_config"]))
    encoder.load_state_dict(ckpt["state_dict"])
    encoder.eval()
    encoder.requires_grad_(False)
    return encoder.to(map_location)


def _feature_scale(data: InteractionFrames) -> tuple[float, float]:
    """Position and velocity scales: the train split's per-axis std, averaged over the two axes
    (one scale per quantity keeps the geometry of relative positions)."""
    from prism_rl.train.encoder import feature_statistics

    _, std = feature_statistics(data)
    return float(std[:2].mean()), float(std[2:].mean())


@torch.no_grad()
def embed(model: T4PEncoder, data: InteractionFrames, batch_frames: int, device: torch.device,
          ttt: bool = True) -> dict[str, dict[str, Any]]:
    """Outputs for every target of ``data`` in stored order, without and (``ttt``) with test-time
    adapted tokens: ``{"no_ttt": ..., "ttt": ...}``, each with ``z`` ``[B, d]``, ``mu`` ``[B]``,
    ``window`` ``[B, T, 4]``, ``recon`` ``[B, T, 2]``, ``forecast`` ``[B, T_f, 2]`` and ``loss``
    (the window loss per term, mean over frames)."""
    was_training = model.training
    model.eval()
    variants = ("no_ttt", "ttt") if ttt else ("no_ttt",)
    parts: dict[str, dict[str, list[torch.Tensor]]] = {v: {} for v in variants}
    sums: dict[str, dict[str, float]] = {v: {} for v in variants}
    frames = 0
    try:
        for batch in data.batches(batch_frames, shuffle=False):
            batch = batch.to(device)
            history, mask, target = batch["history"], batch["history_mask"], batch["target"]
            frames += history.shape[0]
            for variant in variants:
                tokens = model.adapt(history, mask) if variant == "ttt" else None
                out = {
                    "z": model.encode(history, mask, tokens)[target],
                    "mu": batch["stiffness"][target],
                    "window": history[target],
                    "recon": model.reconstruct_window(history, mask, tokens)[target],
                    "forecast": model.forecast(history, mask, tokens)[target],
                }
                for k, v in out.items():
                    parts[variant].setdefault(k, []).append(v.detach().cpu())
                for k, v in model.window_loss(history, mask, tokens).items():
                    sums[variant][k] = sums[variant].get(k, 0.0) + float(v.sum())
    finally:
        model.train(was_training)
    result = {}
    for variant in variants:
        result[variant] = {k: torch.cat(v) for k, v in parts[variant].items()}
        result[variant]["loss"] = {k: s / max(frames, 1) for k, s in sums[variant].items()}
    return result


def _metrics(out: dict[str, Any], th: int, subset: torch.Tensor, suffix: str, loss_prefix: str,
             probe_train: dict[str, torch.Tensor] | None, ridge: float) -> dict[str, float]:
    """Table 1 metrics of one variant's outputs (``suffix`` appended to every name but the
    window-loss terms, which are named ``<loss_prefix>/<term>``)."""
    window, recon = out["window"], out["recon"]
    metrics = {
        "manifold_rank": manifold_rank(out["z"][subset], out["mu"][subset]),
        "recon_ade": reconstruction_ade(recon, window[..., :2]),
        "recon_ade_history": reconstruction_ade(recon[:, :th], window[:, :th, :2]),
        "recon_ade_future": reconstruction_ade(recon[:, th:], window[:, th:, :2]),
        "forecast_ade": reconstruction_ade(out["forecast"], window[:, th:, :2]),
    }
    if probe_train is not None:
        metrics["probe_mae"] = linear_probe_mae(probe_train["z"], probe_train["mu"], out["z"], out["mu"], ridge=ridge)
    metrics = {f"{k}{suffix}": v for k, v in metrics.items()}
    metrics.update({f"{loss_prefix}/{k}": v for k, v in out["loss"].items()})
    return metrics


def evaluate(model: T4PEncoder, split: InteractionFrames, cfg, device: torch.device, ttt: bool,
             probe_train: dict[str, dict[str, torch.Tensor]] | None = None):
    """Metrics of one split: without test-time training (``*_no_ttt``, and ``loss/*``: the
    window loss, the validation objective) and with it (the plain names, as the other Table 1
    rows, and ``loss_ttt/*``). Returns ``(metrics, outputs)``."""
    out = embed(model, split, cfg.eval.batch_frames, device, ttt=ttt)
    n = out["no_ttt"]["z"].shape[0]
    subset = evaluation_subset(n, cfg.eval.rank_subset, cfg.eval.subset_seed)
    th = model.config.history_frames
    probe = probe_train or {}
    metrics = _metrics(out["no_ttt"], th, subset, "_no_ttt", "loss", probe.get("no_ttt"), cfg.eval.probe_ridge)
    if ttt:
        metrics.update(_metrics(out["ttt"], th, subset, "", "loss_ttt", probe.get("ttt"), cfg.eval.probe_ridge))
    for variant in out.values():
        variant["subset"] = subset
    return metrics, out


def train_t4p(cfg, data: dict[str, InteractionFrames] | None = None) -> dict[str, Any]:
    """Pre-train T4P (``cfg``: an :class:`~prism_rl.train.encoder.EncoderTrainConfig` with
    ``model.name == "t4p"``); return the summary written to ``metrics.json``. ``data``
    (``{"train", "val", "test"}``) skips loading from ``cfg.data.path`` (tests)."""
    from tqdm.auto import tqdm

    from prism_rl.train.encoder import (
        CHECKPOINT_FORMAT,
        CHECKPOINT_NAME,
        _load_data,
        _plain,
        _save_atomic,
        _subset_targets,
        load_checkpoint,
        make_scheduler,
    )

    cfg.validate()
    model_cfg = model_config(cfg.model, cfg.data.history)
    row = str(cfg.model.get("row", "t4p"))
    label = str(cfg.model.get("label", "T4P"))
    t_start = time.perf_counter()
    if cfg.num_threads is not None:
        torch.set_num_threads(int(cfg.num_threads))
    torch.manual_seed(cfg.seed)
    device = torch.device(cfg.device)
    out_dir = Path(cfg.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    data = data if data is not None else _load_data(cfg)
    for name in ("train", "val", "test"):
        if name not in data:
            raise KeyError(f"train_t4p: data lacks the {name!r} split")
        if data[name].num_targets < 3:
            raise ValueError(f"train_t4p: the {name} split has {data[name].num_targets} targets; at least 3 needed")

    model = T4PEncoder(model_cfg)
    model.set_feature_scale(*_feature_scale(data["train"]))
    model.to(device)
    optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.optim.lr, betas=tuple(cfg.optim.betas),
                                  eps=cfg.optim.eps, weight_decay=cfg.optim.weight_decay)
    steps_per_epoch = math.ceil(data["train"].num_frames / cfg.batch_frames)
    scheduler = make_scheduler(optimizer, cfg.schedule, steps_per_epoch * cfg.epochs)
    writer = None
    if cfg.log.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(log_dir=str(out_dir / "tb"))
    generator = torch.Generator().manual_seed(cfg.seed)
    ckpt_path = out_dir / CHECKPOINT_NAME
    best_val, best_epoch, step, train_seconds = math.inf, -1, 0, 0.0
    history: list[dict[str, Any]] = []
    try:
        for epoch in range(cfg.epochs):
            t_epoch = time.perf_counter()
            model.train()
            bar = tqdm(total=steps_per_epoch, desc=f"t4p epoch {epoch + 1}/{cfg.epochs}",
                       disable=not cfg.progress, leave=False)
            for batch in data["train"].batches(cfg.batch_frames, shuffle=True, generator=generator):
                batch = batch.to(device)
                total, terms = model.pretext_loss(batch["history"], batch["history_mask"], generator)
                optimizer.zero_grad(set_to_none=True)
                total.backward()
                grad_norm = None
                if cfg.optim.grad_clip is not None:
                    grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.optim.grad_clip)
                optimizer.step()
                scheduler.step()
                step += 1
                if writer is not None and step % cfg.log.every_steps == 0:
                    for k, v in terms.items():
                        writer.add_scalar(f"train/{k}", float(v.detach()), step)
                    writer.add_scalar("train/lr", optimizer.param_groups[0]["lr"], step)
                    if grad_norm is not None:
                        writer.add_scalar("train/grad_norm", float(grad_norm), step)
                bar.set_postfix({k: f"{float(v.detach()):.3f}" for k, v in terms.items()})
                bar.update(1)
            bar.close()
            train_seconds += time.perf_counter() - t_epoch
            # validation: the self-supervised objective (selection) and, for monitoring only, rho
            val_metrics, _ = evaluate(model, data["val"], cfg, device, ttt=False)
            if writer is not None:
                for k, v in val_metrics.items():
                    writer.add_scalar(f"val/{k}", v, epoch + 1)
            history.append({"epoch": epoch + 1, "step": step, **val_metrics})
            if val_metrics["loss/objective"] < best_val:
                best_val, best_epoch = val_metrics["loss/objective"], epoch + 1
                _save_atomic({
                    "format": CHECKPOINT_FORMAT,
                    "model": "t4p",
                    "encoder_config": _plain(model.config),
                    "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
                    "train_config": _plain(cfg),
                    "epoch": epoch + 1,
                    "val_metrics": val_metrics,
                }, ckpt_path)

        # --- test the best checkpoint, as deployed (test-time training on) and without it
        model.load_state_dict(load_checkpoint(ckpt_path, map_location=device)["state_dict"])
        ttt = model.config.ttt_steps > 0
        train_out = embed(model, data["train"], cfg.eval.batch_frames, device, ttt=ttt)
        probe_train = {v: _subset_targets(o, cfg.eval.probe_train_max, cfg.eval.subset_seed)
                       for v, o in train_out.items()}
        test_metrics, test_out = evaluate(model, data["test"], cfg, device, ttt=ttt, probe_train=probe_train)
        if not ttt:  # no test-time training configured: the plain names are the untrained tokens'
            test_metrics.update({k[: -len("_no_ttt")]: v for k, v in test_metrics.items() if k.endswith("_no_ttt")})
        shown = test_out["ttt" if ttt else "no_ttt"]
        subset = shown["subset"]
        _save_atomic({"z": shown["z"][subset].contiguous(), "mu": shown["mu"][subset].contiguous(), "index": subset},
                     out_dir / "test_embeddings.pt")
        summary = {
            "row": row,
            "label": label,
            "model": "t4p",
            "seed": cfg.seed,
            "best_epoch": best_epoch,
            "steps": step,
            "test": test_metrics,
            "val_history": history,
            "dataset": {k: {"frames": v.num_frames, "targets": v.num_targets} for k, v in data.items()},
            "seconds": {"train": train_seconds, "total": time.perf_counter() - t_start},
            "checkpoint": CHECKPOINT_NAME,
        }
        atomic_write_json(out_dir / "metrics.json", summary)
        if writer is not None:
            for k, v in test_metrics.items():
                writer.add_scalar(f"test/{k}", v, step)
            n_proj = min(cfg.log.projector_samples, int(subset.numel()))
            if n_proj > 0:
                writer.add_embedding(shown["z"][subset][:n_proj],
                                     metadata=[f"{m:.3f}" for m in shown["mu"][subset][:n_proj].tolist()],
                                     global_step=step, tag="test_z")
            writer.add_hparams(flatten_hparams(_plain(cfg)),
                               {f"hparam/{k}": v for k, v in test_metrics.items() if math.isfinite(v)},
                               run_name="hparams")
    finally:
        if writer is not None:
            writer.close()
    return summary
