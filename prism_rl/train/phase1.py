"""What the two phase-1 trainers share: PRISM's (:mod:`prism_rl.train.encoder`) and the T4P
baseline's (:mod:`prism_rl.train.t4p`), both run by ``prism-train-encoder``.

One run: :func:`start_run` (seeds, threads, device, run directory, the dataset's three splits,
TensorBoard), per step :func:`optimizer_step` and :func:`log_train_step`, and :func:`finish_run`
(``test_embeddings.pt``, ``metrics.json``, the test metrics, projector and hyperparameters in
TensorBoard). Also the input statistics (:func:`feature_statistics`), the learning-rate schedule
(:func:`make_scheduler`) and the probe's train subset (:func:`subset_targets`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from prism_rl.data.interactions import SPLITS, InteractionFrames, build_dataset, load_dataset
from prism_rl.hparams import flatten_hparams
from prism_rl.io import atomic_write_json
from prism_rl.metrics import evaluation_subset
from prism_rl.train.checkpoint import plain_config, save_checkpoint
from prism_rl.train.encoder_config import EncoderTrainConfig, ScheduleConfig

__all__ = [
    "CHECKPOINT_NAME",
    "Run",
    "feature_statistics",
    "finish_run",
    "load_data",
    "log_train_step",
    "make_scheduler",
    "optimizer_step",
    "start_run",
    "subset_targets",
]

#: the best checkpoint (lowest validation objective) in a run directory
CHECKPOINT_NAME = "checkpoint_best.pt"


def feature_statistics(data: InteractionFrames) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and std ``[F]`` of every valid frame of every agent slot of ``data`` (float64 sums)."""
    frames = data.frames
    x = frames["history"][frames["history_mask"]].double()  # [V, F]
    if x.shape[0] < 2:
        raise ValueError("feature_statistics: needs at least 2 valid frames")
    std = x.std(dim=0).clamp_min(1e-6)
    return x.mean(dim=0).float(), std.float()


def make_scheduler(optimizer: torch.optim.Optimizer, cfg: ScheduleConfig, total_steps: int):
    """``LambdaLR``: warm-up over ``warmup_steps``, then cosine / linear / constant to the end."""
    warmup = min(cfg.warmup_steps, max(total_steps - 1, 0))

    def factor(step: int) -> float:
        if warmup > 0 and step < warmup:
            return (step + 1) / warmup
        if cfg.name == "constant":
            return 1.0
        span = max(total_steps - warmup - 1, 1)
        progress = min(max(step - warmup, 0) / span, 1.0)
        shape = 0.5 * (1.0 + math.cos(math.pi * progress)) if cfg.name == "cosine" else 1.0 - progress
        return cfg.min_lr_ratio + (1.0 - cfg.min_lr_ratio) * shape

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


def load_data(cfg: EncoderTrainConfig) -> dict[str, InteractionFrames]:
    """The dataset at ``cfg.data.path`` (built first with ``build_if_missing`` / ``overwrite``)."""
    path = Path(cfg.data.path)
    if cfg.overwrite_data or (cfg.build_if_missing and not (path / "meta.json").exists()):
        build_dataset(cfg.data, overwrite=cfg.overwrite_data)
    return load_dataset(path, expected=cfg.data)


def subset_targets(out: dict[str, torch.Tensor], limit: int, seed: int) -> dict[str, torch.Tensor]:
    """``z`` and ``mu`` of a fixed seeded subset of at most ``limit`` targets (the probe's train set)."""
    idx = evaluation_subset(out["z"].shape[0], limit, seed)
    return {"z": out["z"][idx], "mu": out["mu"][idx]}


@dataclass
class Run:
    """One phase-1 run: ``device``, ``out_dir``, the ``data`` splits, the TensorBoard ``writer``
    (None when off), the seeded minibatch ``generator`` and the start time ``t_start``."""

    device: torch.device
    out_dir: Path
    data: dict[str, InteractionFrames]
    writer: Any
    generator: torch.Generator
    t_start: float

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def start_run(cfg: EncoderTrainConfig, data: dict[str, InteractionFrames] | None = None, who: str = "train") -> Run:
    """Validate ``cfg`` (before any work), seed torch, set threads, load (``data`` None) and check the
    splits, then make the run directory and open TensorBoard."""
    cfg.validate()
    t_start = time.perf_counter()
    if cfg.num_threads is not None:
        torch.set_num_threads(int(cfg.num_threads))
    torch.manual_seed(cfg.seed)
    out_dir = Path(cfg.out_dir)
    data = data if data is not None else load_data(cfg)
    for name in SPLITS:
        if name not in data:
            raise KeyError(f"{who}: data lacks the {name!r} split")
        if data[name].num_targets < 3:
            raise ValueError(f"{who}: the {name} split has {data[name].num_targets} targets; at least 3 needed")
    out_dir.mkdir(parents=True, exist_ok=True)  # only now: a bad or missing dataset leaves no run directory
    writer = None
    if cfg.log.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(log_dir=str(out_dir / "tb"))
    return Run(torch.device(cfg.device), out_dir, data, writer, torch.Generator().manual_seed(cfg.seed), t_start)


def optimizer_step(parameters, total: torch.Tensor, optimizer: torch.optim.Optimizer, scheduler,
                   grad_clip: float | None) -> torch.Tensor | None:
    """Backward ``total``, clip the global gradient norm (``grad_clip``; None: no clipping), step
    the optimiser and the schedule; returns the norm before clipping (None without clipping)."""
    parameters = list(parameters)
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    grad_norm = torch.nn.utils.clip_grad_norm_(parameters, grad_clip) if grad_clip is not None else None
    optimizer.step()
    scheduler.step()
    return grad_norm


def log_train_step(run: Run, cfg: EncoderTrainConfig, step: int, terms: dict[str, torch.Tensor],
                   optimizer: torch.optim.Optimizer, grad_norm: torch.Tensor | None) -> None:
    """Every ``log.every_steps`` steps: the loss terms, the learning rate and the gradient norm."""
    if run.writer is None or step % cfg.log.every_steps != 0:
        return
    for k, v in terms.items():
        run.writer.add_scalar(f"train/{k}", float(v.detach()), step)
    run.writer.add_scalar("train/lr", optimizer.param_groups[0]["lr"], step)
    if grad_norm is not None:
        run.writer.add_scalar("train/grad_norm", float(grad_norm), step)


def finish_run(run: Run, cfg: EncoderTrainConfig, *, row: str, label: str, best_epoch: int, step: int,
               test_metrics: dict[str, float], history: list[dict[str, Any]], train_seconds: float,
               z: torch.Tensor, mu: torch.Tensor, subset: torch.Tensor, **extra: Any) -> dict[str, Any]:
    """Write ``test_embeddings.pt`` (``z`` ``[N, D]`` / ``mu`` ``[N]`` of the test targets at
    ``subset``), ``metrics.json`` (row, label, seed, regime, the histories' ``valid_key``, best epoch, steps, the test metrics, the
    validation history, split sizes, seconds, ``extra``) and the test metrics, projector and
    hyperparameters to TensorBoard. Returns the summary written to ``metrics.json``."""
    save_checkpoint(run.out_dir / "test_embeddings.pt",
                    {"z": z[subset].contiguous(), "mu": mu[subset].contiguous(), "index": subset})
    summary = {
        "row": row, "label": label, **extra, "seed": cfg.seed, "regime": str(cfg.data.env.get("regime", "default")),
        "valid_key": list(cfg.data.valid_key),  # what the histories held (prism_rl.data.interactions.VALID_KEYS)
        "best_epoch": best_epoch, "steps": step,
        "test": test_metrics, "val_history": history,
        "dataset": {k: {"frames": v.num_frames, "targets": v.num_targets} for k, v in run.data.items()},
        "seconds": {"train": train_seconds, "total": time.perf_counter() - run.t_start},
        "checkpoint": CHECKPOINT_NAME,
    }
    atomic_write_json(run.out_dir / "metrics.json", summary)
    if run.writer is not None:
        for k, v in test_metrics.items():
            run.writer.add_scalar(f"test/{k}", v, step)
        n_proj = min(cfg.log.projector_samples, int(subset.numel()))
        if n_proj > 0:
            run.writer.add_embedding(z[subset][:n_proj], metadata=[f"{m:.3f}" for m in mu[subset][:n_proj].tolist()],
                                     global_step=step, tag="test_z")
        run.writer.add_hparams(flatten_hparams(plain_config(cfg)),
                               {f"hparam/{k}": v for k, v in test_metrics.items() if math.isfinite(v)},
                               run_name="hparams")
    return summary
