"""``prism-train-encoder``: phase 1 of PRISM, the encoder trained with Recon / RnC / Reg (Hydra).

Reads ``conf/train_encoder.yaml`` (plus one ``conf/objective/*.yaml``: the terms one row of the paper's
Table 1 uses), loads (or, with ``data.build_if_missing=true``, builds) the interaction dataset, trains
:class:`~prism_rl.models.PrismEncoder` and writes into the Hydra run directory:

- ``tb/``: TensorBoard: every loss term per step, validation metrics per epoch, the test
  embeddings in the projector (mu as metadata), hyperparameters with the test metrics;
- ``checkpoint_best.pt``: the weights with the lowest validation objective and their configs, the
  statistics of ``z`` over the training split (:mod:`prism_rl.train.style_stats`),
  written atomically, loadable with ``torch.load(..., weights_only=True)``;
  :func:`prism_rl.train.checkpoint.load_encoder` returns the frozen encoder
  (:class:`~prism_rl.models.StandardizedEncoder` around the ``PrismEncoder``) that ``StyleEncoder`` takes;
- ``metrics.json``: the test metrics of the best checkpoint (what the report aggregates);
- ``test_embeddings.pt``: ``z`` and ``mu`` of the fixed test subset (for the t-SNE figure).

Table 1 in one multirun (7 rows x 3 seeds), then the report (see ``docs/table1/README.md``)::

    prism-build-interactions                  # python -m prism_rl.data
    prism-train-encoder -m objective=full,recon_only,reg_only,rnc_only,recon_reg,rnc_reg,recon_rnc seed=0,1,2
    prism-encoder-report outputs/encoder/sweep_<stamp> --out docs/table1   # python -m prism_rl.eval.table1 ...

``model=t4p`` (``conf/model/t4p.yaml``) trains the T4P baseline row instead
(:mod:`prism_rl.train.t4p`, the same outputs). The training loop reads top to bottom in
:func:`train`: numbers live in :class:`~prism_rl.train.encoder_config.EncoderTrainConfig`; what the
two trainers share is :mod:`prism_rl.train.phase1`; the Table 1 report is :mod:`prism_rl.eval.table1`.
"""

from __future__ import annotations

import json
import logging
import math
import sys
import time
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

from prism_rl.data.interactions import InteractionFrames, regime_argv, verify_dataset
from prism_rl.metrics import (
    evaluation_subset,
    linear_probe_mae,
    manifold_rank,
    reconstruction_ade,
    stiffness_mae,
)
from prism_rl.models import StandardizedEncoder
from prism_rl.objectives import TERMS, PrismLoss
from prism_rl.train.checkpoint import encoder_payload, load_encoder_checkpoint, plain_config, save_checkpoint
from prism_rl.train.style_stats import style_statistics, with_style_statistics
from prism_rl.train.encoder_config import EncoderTrainConfig, config_from_dict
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

__all__ = [
    "CHECKPOINT_NAME",
    "embed",
    "evaluate",
    "feature_statistics",
    "forward_batch",
    "main",
    "make_encoder",
    "make_scheduler",
    "retest",
    "train",
]

log = logging.getLogger(__name__)


def make_encoder(cfg: EncoderTrainConfig, mean: torch.Tensor | None = None, std: torch.Tensor | None = None) -> StandardizedEncoder:
    """A fresh :class:`StandardizedEncoder` (``T`` = ``data.history``)."""
    from prism_rl.models import PrismEncoder, PrismEncoderConfig

    values = dict(cfg.encoder)
    values["T"] = cfg.data.history
    return StandardizedEncoder(PrismEncoder(PrismEncoderConfig(**values)), mean, std)


def forward_batch(encoder: StandardizedEncoder, loss: PrismLoss, batch: TensorDict,
                  recon_units: str) -> tuple[torch.Tensor, dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """Encode every agent of every frame of ``batch`` once, score its targets.

    Returns ``(total, terms, outputs)`` with ``outputs``: ``z`` ``[B, D]``, ``mu`` ``[B]``,
    ``history`` ``[B, T, 4]`` of the ``B`` targets, and ``recon`` ``[B, T, 4]`` (input units,
    detached) / ``mu_hat`` ``[B]`` where the head ran. The Recon term is the MSE of the histories
    in ``recon_units`` (``"raw"``: metres and m/s; ``"standardized"``: unit-variance features).
    """
    history = batch["history"]
    target = batch["target"]
    z_all = encoder(history, batch["history_mask"])  # [M, A, D]
    z = z_all[target]  # [B, D]
    out = {"z": z, "mu": batch["stiffness"][target], "history": history[target]}
    recon_cmp = target_cmp = None  # what the Recon term compares, in recon_units
    recon_in = loss.head_input(z, "recon")
    if recon_in is not None:
        recon_std = encoder.reconstruct_standardized(recon_in)
        recon_raw = recon_std * encoder.std + encoder.mean
        out["recon"] = recon_raw.detach()  # metres / m/s, for the ADE
        if recon_units == "raw":
            recon_cmp, target_cmp = recon_raw, out["history"]
        else:
            recon_cmp, target_cmp = recon_std, encoder.standardize(out["history"])
    reg_in = loss.head_input(z, "reg")
    if reg_in is not None:
        out["mu_hat"] = encoder.regress(reg_in)
    total, terms = loss(z, out["mu"], target=target_cmp, recon=recon_cmp, mu_hat=out.get("mu_hat"))
    return total, terms, out


@torch.no_grad()
def embed(encoder, loss: PrismLoss, data: InteractionFrames, batch_frames: int, device: torch.device,
          recon_units: str) -> dict[str, torch.Tensor]:
    """Eval-mode outputs for every target of ``data`` in stored order, plus the mean of every loss
    term over minibatches of ``batch_frames`` (weighted by their target counts)."""
    was_training = encoder.training
    encoder.eval()
    parts: dict[str, list[torch.Tensor]] = {}
    sums: dict[str, float] = {}
    count = 0
    try:
        for batch in data.batches(batch_frames, shuffle=False):
            batch = batch.to(device)
            _, terms, out = forward_batch(encoder, loss, batch, recon_units)
            b = out["z"].shape[0]
            count += b
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + float(v) * b
            for k, v in out.items():
                parts.setdefault(k, []).append(v.detach().cpu())
    finally:
        encoder.train(was_training)
    result = {k: torch.cat(v) for k, v in parts.items()}
    result["loss"] = {k: s / max(count, 1) for k, s in sums.items()}
    return result


def evaluate(
    encoder, loss: PrismLoss, split: InteractionFrames, cfg: EncoderTrainConfig, device: torch.device,
    loss_batch_frames: int, probe_train: dict[str, torch.Tensor] | None = None,
) -> tuple[dict[str, float], dict[str, torch.Tensor]]:
    """Metrics of one split: mean loss terms (``loss/<term>``), stiffness MAE of the regression
    head, reconstruction ADE (m), manifold rank on the fixed subset, and with ``probe_train``
    (``z``/``mu`` of train targets) the linear-probe MAE. Returns ``(metrics, outputs)``."""
    out = embed(encoder, loss, split, loss_batch_frames, device, cfg.recon_units)
    metrics: dict[str, float] = {f"loss/{k}": v for k, v in out.pop("loss").items()}
    n = out["z"].shape[0]
    if "mu_hat" in out:
        metrics["stiffness_mae"] = stiffness_mae(out["mu_hat"], out["mu"])
    if "recon" in out:
        metrics["recon_ade"] = reconstruction_ade(out["recon"], out["history"])
    subset = evaluation_subset(n, cfg.eval.rank_subset, cfg.eval.subset_seed)
    metrics["manifold_rank"] = manifold_rank(out["z"][subset], out["mu"][subset])
    if probe_train is not None:
        metrics["probe_mae"] = linear_probe_mae(
            probe_train["z"], probe_train["mu"], out["z"], out["mu"], ridge=cfg.eval.probe_ridge
        )
    out["subset"] = subset
    return metrics, out


def train(cfg: EncoderTrainConfig, data: dict[str, InteractionFrames] | None = None) -> dict[str, Any]:
    """Train one Table 1 row; return the summary written to ``metrics.json``.

    ``data`` (``{"train", "val", "test"}`` splits) skips loading from ``cfg.data.path`` (tests).
    ``model=t4p`` trains the T4P baseline instead (:func:`prism_rl.train.t4p.train_t4p`).
    """
    from tqdm.auto import tqdm

    cfg.validate()
    if cfg.retest_checkpoint is not None:
        return retest(cfg, data)
    if cfg.model["name"] == "t4p":
        from prism_rl.train.t4p import train_t4p

        return train_t4p(cfg, data)
    run = start_run(cfg, data)
    device, data = run.device, run.data

    mean, std = feature_statistics(data["train"]) if cfg.standardize_inputs else (None, None)
    encoder = make_encoder(cfg, mean, std).to(device)
    loss = PrismLoss(cfg.objective.loss_config())
    optimizer = torch.optim.AdamW(
        encoder.parameters(), lr=cfg.optim.lr, betas=tuple(cfg.optim.betas), eps=cfg.optim.eps,
        weight_decay=cfg.optim.weight_decay,
    )
    steps_per_epoch = math.ceil(data["train"].num_frames / cfg.batch_frames)
    total_steps = steps_per_epoch * cfg.epochs
    scheduler = make_scheduler(optimizer, cfg.schedule, total_steps)
    ckpt_path = run.out_dir / CHECKPOINT_NAME
    best_val = math.inf
    best_epoch = -1
    history: list[dict[str, Any]] = []
    step = 0
    train_seconds = 0.0
    try:
        for epoch in range(cfg.epochs):
            t_epoch = time.perf_counter()
            encoder.train()
            bar = tqdm(total=steps_per_epoch, desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=not cfg.progress, leave=False)
            for batch in data["train"].batches(cfg.batch_frames, shuffle=True, generator=run.generator):
                batch = batch.to(device)
                if int(batch["target"].sum()) < 2:
                    bar.update(1)
                    continue
                total, terms, _ = forward_batch(encoder, loss, batch, cfg.recon_units)
                grad_norm = optimizer_step(encoder.parameters(), total, optimizer, scheduler, cfg.optim.grad_clip)
                step += 1
                log_train_step(run, cfg, step, terms, optimizer, grad_norm)
                bar.set_postfix({k: f"{float(v.detach()):.3f}" for k, v in terms.items() if k in TERMS or k == "total"})
                bar.update(1)
            bar.close()
            train_seconds += time.perf_counter() - t_epoch
            val_metrics, _ = evaluate(encoder, loss, data["val"], cfg, device, cfg.batch_frames)
            val_objective = val_metrics["loss/objective"]
            if run.writer is not None:
                for k, v in val_metrics.items():
                    run.writer.add_scalar(f"val/{k}", v, epoch + 1)
            history.append({"epoch": epoch + 1, "step": step, **val_metrics})
            if val_objective < best_val:
                best_val, best_epoch = val_objective, epoch + 1
                save_checkpoint(ckpt_path, encoder_payload(encoder, cfg, epoch + 1, val_metrics))

        best = load_encoder_checkpoint(ckpt_path, map_location=device)
        summary = _test_best(run, cfg, encoder, loss, best, best_epoch=best_epoch, step=step, history=history,
                             train_seconds=train_seconds)
        # the statistics of z over the training split, for policies that standardise it
        encoder.load_state_dict(best["state_dict"])
        mean, std, count = style_statistics(encoder, data["train"], cfg.eval.batch_frames)
        save_checkpoint(ckpt_path, with_style_statistics(
            best, mean.cpu(), std.cpu(), {"dataset": str(cfg.data.path), "split": "train", "targets": count}))
    finally:
        run.close()
    return summary


def _test_best(run, cfg: EncoderTrainConfig, encoder: StandardizedEncoder, loss: PrismLoss, best: dict[str, Any],
               **summary: Any) -> dict[str, Any]:
    """Test the weights of checkpoint ``best`` (test split; linear probe fitted on the train split)
    and write ``metrics.json`` / ``test_embeddings.pt`` (:func:`~prism_rl.train.phase1.finish_run`)."""
    encoder.load_state_dict(best["state_dict"])
    train_out = embed(encoder, loss, run.data["train"], cfg.eval.batch_frames, run.device, cfg.recon_units)
    probe_train = subset_targets(train_out, cfg.eval.probe_train_max, cfg.eval.subset_seed)
    test_metrics, test_out = evaluate(
        encoder, loss, run.data["test"], cfg, run.device, cfg.batch_frames, probe_train=probe_train
    )
    return finish_run(run, cfg, row=cfg.objective.name, label=cfg.objective.label, test_metrics=test_metrics,
                      z=test_out["z"], mu=test_out["mu"], subset=test_out["subset"], **summary)


#: what a checkpoint's recorded ``train_config`` must share with the config that re-tests it
RETEST_FIELDS = ("seed", "epochs", "batch_frames", "encoder", "standardize_inputs", "recon_units", "objective",
                 "optim", "schedule", "model")


def retest_source(cfg: EncoderTrainConfig) -> dict[str, Any]:
    """The checkpoint ``cfg.retest_checkpoint``, refused (``ValueError`` naming the fields) unless its
    recorded training config equals ``cfg`` in :data:`RETEST_FIELDS` and in the fields that determine the data
    (:meth:`~prism_rl.data.InteractionDataConfig.generation_dict`)."""
    path = cfg.retest_checkpoint
    best = load_encoder_checkpoint(path)
    if best.get("model", "prism") != "prism":
        raise ValueError(f"retest_checkpoint={path!r}: a {best.get('model')!r} checkpoint; only model=prism is re-tested")
    recorded, mine = best.get("train_config") or {}, plain_config(cfg)
    differ = [(k, recorded.get(k), mine.get(k)) for k in RETEST_FIELDS if recorded.get(k) != mine.get(k)]
    try:  # the fields that determine the data (not where it lives)
        data_diff = cfg.data.generation_differences(recorded.get("data"))
    except (TypeError, ValueError):  # no valid data config recorded: every field differs
        data_diff = [(k, None, v) for k, v in sorted(cfg.data.generation_dict().items())]
    differ += [(f"data.{k}", theirs, ours) for k, theirs, ours in data_diff]
    if differ:
        shown = "; ".join(f"{k}: checkpoint {theirs!r}, config {ours!r}" for k, theirs, ours in differ)
        raise ValueError(f"retest_checkpoint={path!r} was trained with another config ({shown}); "
                         "re-test it with the overrides it was trained with")
    return best


def retest(cfg: EncoderTrainConfig, data: dict[str, InteractionFrames] | None = None) -> dict[str, Any]:
    """Re-test ``cfg.retest_checkpoint`` (a run directory lost, its checkpoint kept): the test metrics
    and embeddings :func:`train` would have written, into ``cfg.out_dir`` with a copy of the checkpoint.
    ``metrics.json`` has ``retested_from`` (the path), ``best_epoch`` from the checkpoint, no validation
    history and ``seconds.train`` None (the training time was not recorded in the checkpoint)."""
    best = retest_source(cfg)
    run = start_run(cfg, data, who="retest")
    try:
        save_checkpoint(run.out_dir / CHECKPOINT_NAME, best)
        encoder = make_encoder(cfg).to(run.device)
        loss = PrismLoss(cfg.objective.loss_config())
        summary = _test_best(run, cfg, encoder, loss, best, best_epoch=int(best.get("epoch", -1)), step=0,
                             history=[], train_seconds=None, retested_from=str(cfg.retest_checkpoint))
    finally:
        run.close()
    return summary


# ----------------------------------------------------------------------------- entry point
def _validate(values: dict[str, Any], run_dir: Path | None) -> EncoderTrainConfig:
    """The whole ``prism-train-encoder`` config, and the dataset it reads (unless it builds one):
    its metadata, config and every split's content checksum (:func:`verify_dataset`)."""
    values = {**values, "out_dir": str(run_dir) if run_dir is not None else values.get("out_dir", "")}
    cfg = config_from_dict(values)
    path = Path(cfg.data.path)
    if not cfg.overwrite_data and not (cfg.build_if_missing and not (path / "meta.json").exists()):
        verify_dataset(path, expected=cfg.data)
    if cfg.retest_checkpoint is not None:
        retest_source(cfg)
    return cfg


def _job(cfg: EncoderTrainConfig, _run_dir: Path) -> float:
    summary = train(cfg)
    test = summary["test"]
    log.info("test metrics:\n%s", json.dumps({"row": summary["row"], "seed": summary["seed"], **test}, indent=2))
    return float(test["loss/objective"])


def main(argv: list[str] | None = None) -> None:
    """``prism-train-encoder``: Hydra entry point (``conf/train_encoder.yaml``); every job's config and
    dataset are checked before Hydra writes anything (:func:`prism_rl.launch.hydra_app`)."""
    from prism_rl.invocation import invoked_as
    from prism_rl.launch import hydra_app
    from prism_rl.validation import check_device

    argv = regime_argv(list(sys.argv[1:] if argv is None else argv))
    hydra_app(invoked_as("train-encoder", "prism-train-encoder"), "train_encoder", _validate, _job, argv,
              job_name="encoder", check_machine=lambda cfg: check_device(cfg.device))


if __name__ == "__main__":
    main()
