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
``"model": "t4p"``; :func:`prism_rl.train.checkpoint.load_encoder` returns the frozen
``T4PEncoder``, which ``StyleEncoder`` and ``prism-train policy=prism encoder.checkpoint=...``
take as they take PRISM's), ``metrics.json``, ``test_embeddings.pt`` and ``tb/``.
"""

from __future__ import annotations

import math
import time
from typing import Any

import torch

from prism_rl.data.interactions import InteractionFrames
from prism_rl.metrics import evaluation_subset, linear_probe_mae, manifold_rank, reconstruction_ade
from prism_rl.models.t4p import T4PEncoder
from prism_rl.train.checkpoint import encoder_payload, load_encoder_checkpoint, save_checkpoint
from prism_rl.train.encoder_config import EncoderTrainConfig, t4p_config
from prism_rl.train.phase1 import (
    CHECKPOINT_NAME,
    feature_statistics,
    finish_run,
    log_train_step,
    make_scheduler,
    optimizer_step,
    start_run,
    subset_targets,
)

__all__ = ["embed", "evaluate", "train_t4p"]


def _feature_scale(data: InteractionFrames) -> tuple[float, float]:
    """Position and velocity scales: the train split's per-axis std, averaged over the two axes
    (one scale per quantity keeps the geometry of relative positions)."""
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


def train_t4p(cfg: EncoderTrainConfig, data: dict[str, InteractionFrames] | None = None) -> dict[str, Any]:
    """Pre-train T4P (``cfg.model["name"] == "t4p"``); return the summary written to
    ``metrics.json``. ``data`` (``{"train", "val", "test"}``) skips loading from ``cfg.data.path``."""
    from tqdm.auto import tqdm

    cfg.validate()
    run = start_run(cfg, data, who="train_t4p")
    device, data = run.device, run.data
    model = T4PEncoder(t4p_config(cfg))
    model.set_feature_scale(*_feature_scale(data["train"]))
    model.to(device)
    optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.optim.lr, betas=tuple(cfg.optim.betas),
                                  eps=cfg.optim.eps, weight_decay=cfg.optim.weight_decay)
    steps_per_epoch = math.ceil(data["train"].num_frames / cfg.batch_frames)
    scheduler = make_scheduler(optimizer, cfg.schedule, steps_per_epoch * cfg.epochs)
    ckpt_path = run.out_dir / CHECKPOINT_NAME
    best_val, best_epoch, step, train_seconds = math.inf, -1, 0, 0.0
    history: list[dict[str, Any]] = []
    try:
        for epoch in range(cfg.epochs):
            t_epoch = time.perf_counter()
            model.train()
            bar = tqdm(total=steps_per_epoch, desc=f"t4p epoch {epoch + 1}/{cfg.epochs}",
                       disable=not cfg.progress, leave=False)
            for batch in data["train"].batches(cfg.batch_frames, shuffle=True, generator=run.generator):
                batch = batch.to(device)
                total, terms = model.pretext_loss(batch["history"], batch["history_mask"], run.generator)
                grad_norm = optimizer_step(model.parameters(), total, optimizer, scheduler, cfg.optim.grad_clip)
                step += 1
                log_train_step(run, cfg, step, terms, optimizer, grad_norm)
                bar.set_postfix({k: f"{float(v.detach()):.3f}" for k, v in terms.items()})
                bar.update(1)
            bar.close()
            train_seconds += time.perf_counter() - t_epoch
            # validation: the self-supervised objective selects the checkpoint; rho is logged only
            val_metrics, _ = evaluate(model, data["val"], cfg, device, ttt=False)
            if run.writer is not None:
                for k, v in val_metrics.items():
                    run.writer.add_scalar(f"val/{k}", v, epoch + 1)
            history.append({"epoch": epoch + 1, "step": step, **val_metrics})
            if val_metrics["loss/objective"] < best_val:
                best_val, best_epoch = val_metrics["loss/objective"], epoch + 1
                save_checkpoint(ckpt_path, encoder_payload(model, cfg, epoch + 1, val_metrics))

        # --- test the best checkpoint, as deployed (test-time training on) and without it
        model.load_state_dict(load_encoder_checkpoint(ckpt_path, map_location=device)["state_dict"])
        ttt = model.config.ttt_steps > 0
        train_out = embed(model, data["train"], cfg.eval.batch_frames, device, ttt=ttt)
        probe_train = {v: subset_targets(o, cfg.eval.probe_train_max, cfg.eval.subset_seed)
                       for v, o in train_out.items()}
        test_metrics, test_out = evaluate(model, data["test"], cfg, device, ttt=ttt, probe_train=probe_train)
        if not ttt:  # no test-time training configured: the plain names are the untrained tokens'
            test_metrics.update({k[: -len("_no_ttt")]: v for k, v in test_metrics.items() if k.endswith("_no_ttt")})
        shown = test_out["ttt" if ttt else "no_ttt"]
        summary = finish_run(run, cfg, row=str(cfg.model.get("row", "t4p")), label=str(cfg.model.get("label", "T4P")),
                             best_epoch=best_epoch, step=step, test_metrics=test_metrics, history=history,
                             train_seconds=train_seconds, z=shown["z"], mu=shown["mu"], subset=shown["subset"],
                             model="t4p")
    finally:
        run.close()
    return summary
