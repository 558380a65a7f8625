"""``prism-train-encoder``: phase 1 of PRISM, the encoder trained with Recon / RnC / Reg (Hydra).

Reads ``conf/train_encoder.yaml`` (plus one ``conf/objective/*.yaml``: the terms one row of the paper's
Table 1 uses), loads (or, with ``data.build_if_missing=true``, builds) the interaction dataset, trains
:class:`~prism_rl.models.PrismEncoder` and writes into the Hydra run directory:

- ``tb/``: TensorBoard: every loss term per step, validation metrics per epoch, the test
  embeddings in the projector (mu as metadata), hyperparameters with the test metrics;
- ``checkpoint_best.pt``: the weights with the lowest validation objective and their configs,
  written atomically, loadable with ``torch.load(..., weights_only=True)``; :func:`load_encoder`
  returns the frozen encoder (:class:`StandardizedEncoder` around the ``PrismEncoder``) that
  ``StyleEncoder`` takes;
- ``metrics.json``: the test metrics of the best checkpoint (what the report aggregates);
- ``test_embeddings.pt``: ``z`` and ``mu`` of the fixed test subset (for the t-SNE figure).

Table 1 in one multirun (7 rows x 3 seeds), then the report (see ``docs/table1/README.md``)::

    prism-build-interactions                  # python -m prism_rl.data
    prism-train-encoder -m objective=full,recon_only,reg_only,rnc_only,recon_reg,rnc_reg,recon_rnc seed=0,1,2
    prism-encoder-report outputs/encoder/sweep_<stamp> --out docs/table1   # python -m prism_rl.train.encoder report ...

The training loop reads top to bottom in :func:`train`: numbers live in :class:`EncoderTrainConfig`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from torch import nn

from prism_rl import CONF_DIR
from prism_rl.data.interactions import (
    InteractionDataConfig,
    InteractionFrames,
    build_dataset,
    load_dataset,
)
from prism_rl.data.interactions import config_from_dict as data_config_from_dict
from prism_rl.hparams import flatten_hparams
from prism_rl.io import atomic_torch_save, atomic_write_bytes, atomic_write_json
from prism_rl.metrics import (
    DEFAULT_PROBE_RIDGE,
    evaluation_subset,
    linear_probe_mae,
    manifold_rank,
    reconstruction_ade,
    stiffness_mae,
)
from prism_rl.objectives import TERMS, PrismLoss, PrismLossConfig

__all__ = [
    "EncoderTrainConfig",
    "EvalConfig",
    "LogConfig",
    "ObjectiveConfig",
    "OptimConfig",
    "ScheduleConfig",
    "StandardizedEncoder",
    "evaluate",
    "load_checkpoint",
    "load_encoder",
    "main",
    "report_main",
    "train",
    "write_report",
]

CHECKPOINT_NAME = "checkpoint_best.pt"
CHECKPOINT_FORMAT = 1
OBJECTIVE_ROWS = ("recon_only", "reg_only", "rnc_only", "recon_reg", "rnc_reg", "recon_rnc", "full")
RECON_UNITS = ("raw", "standardized")


# ----------------------------------------------------------------------------- configuration
@dataclass
class ObjectiveConfig(PrismLossConfig):
    """A Table 1 row: :class:`~prism_rl.objectives.PrismLossConfig` plus its name and table label."""

    name: str = "full"
    label: str = "Full Model (PRISM)"

    def loss_config(self) -> PrismLossConfig:
        names = {f.name for f in dataclasses.fields(PrismLossConfig)}
        return PrismLossConfig(**{k: v for k, v in dataclasses.asdict(self).items() if k in names})


@dataclass
class OptimConfig:
    """AdamW. ``grad_clip``: max global gradient norm (None: no clipping)."""

    lr: float = 3e-3
    weight_decay: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-8
    grad_clip: float | None = 1.0


@dataclass
class ScheduleConfig:
    """Learning-rate schedule per optimiser step: linear warm-up, then ``name`` down to
    ``min_lr_ratio * lr`` at the last step. ``name``: ``cosine``, ``linear`` or ``constant``."""

    name: str = "cosine"
    warmup_steps: int = 100
    min_lr_ratio: float = 0.05


@dataclass
class EvalConfig:
    """Evaluation.

    Attributes:
        rank_subset: test (and val) targets the manifold rank and the t-SNE use (fixed, seeded).
        subset_seed: seed of that subset (the same for every row and seed of Table 1).
        probe_ridge: ridge strength of the linear probe (relative to N, on standardised z).
        probe_train_max: train targets the probe is fitted on (a fixed subset when there are more).
        batch_frames: frames per inference batch.
    """

    rank_subset: int = 2000
    subset_seed: int = 0
    probe_ridge: float = DEFAULT_PROBE_RIDGE
    probe_train_max: int = 50_000
    batch_frames: int = 256


@dataclass
class LogConfig:
    """TensorBoard. ``every_steps``: train-loss logging period; ``projector_samples``: test
    embeddings shown in the projector (0: none)."""

    tensorboard: bool = True
    every_steps: int = 20
    projector_samples: int = 1000


@dataclass
class EncoderTrainConfig:
    """Everything ``prism-train-encoder`` reads (mirrors ``conf/train_encoder.yaml``).

    Attributes:
        seed: seeds initialisation, minibatch order and dropout (not the dataset: ``data.seed``).
        device: torch device.
        num_threads: ``torch.set_num_threads`` (None: leave as is).
        epochs: passes over the train split.
        batch_frames: frames per minibatch; every target of a frame is in the batch (RnC reference
            batch: 256 samples, about 32 frames of the train setting).
        progress: tqdm bars.
        out_dir: run directory (Hydra's output dir); checkpoints, metrics and TensorBoard go there.
        data: :class:`~prism_rl.data.InteractionDataConfig` plus ``build_if_missing`` / ``overwrite``.
        encoder: :class:`~prism_rl.models.PrismEncoderConfig` fields (``T`` comes from ``data.history``).
        standardize_inputs: wrap the encoder in :class:`StandardizedEncoder` with the train split's
            feature mean / std (False: mean 0, std 1).
        recon_units: where the Recon MSE compares histories: ``"raw"`` (metres and m/s, the paper's
            ``||X - X_hat||^2``; positions dominate, which is what the ADE measures) or
            ``"standardized"`` (every feature scaled to unit variance, so velocities weigh as much as
            positions).
        objective: :class:`ObjectiveConfig` (a Table 1 row).
    """

    seed: int = 0
    device: str = "cpu"
    num_threads: int | None = None
    epochs: int = 10
    batch_frames: int = 32
    progress: bool = True
    out_dir: str = "outputs/encoder/run"
    data: InteractionDataConfig = field(default_factory=InteractionDataConfig)
    build_if_missing: bool = False
    overwrite_data: bool = False
    encoder: dict[str, Any] = field(default_factory=dict)
    standardize_inputs: bool = True
    recon_units: str = "raw"
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    log: LogConfig = field(default_factory=LogConfig)

    def validate(self) -> "EncoderTrainConfig":
        for name in ("epochs", "batch_frames"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}={value!r} must be an integer >= 1")
        if self.recon_units not in RECON_UNITS:
            raise ValueError(f"recon_units={self.recon_units!r}; allowed: {', '.join(RECON_UNITS)}")
        if self.schedule.name not in ("cosine", "linear", "constant"):
            raise ValueError(f"schedule.name={self.schedule.name!r}; allowed: cosine, linear, constant")
        if not 0.0 <= self.schedule.min_lr_ratio <= 1.0:
            raise ValueError(f"schedule.min_lr_ratio={self.schedule.min_lr_ratio} must be in [0, 1]")
        if self.schedule.warmup_steps < 0:
            raise ValueError(f"schedule.warmup_steps={self.schedule.warmup_steps} must be >= 0")
        if not self.optim.lr > 0:
            raise ValueError(f"optim.lr={self.optim.lr} must be > 0")
        if self.eval.rank_subset < 3:
            raise ValueError(f"eval.rank_subset={self.eval.rank_subset} must be >= 3")
        if "T" in self.encoder and self.encoder["T"] != self.data.history:
            raise ValueError(f"encoder.T={self.encoder['T']} must equal data.history={self.data.history}")
        self.data.validate()
        return self


def _build(cls, values: dict[str, Any] | None, where: str):
    values = dict(values or {})
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise TypeError(f"unknown {where} option(s) {unknown}; valid options: {', '.join(sorted(names))}")
    for f in dataclasses.fields(cls):
        if f.name in values and isinstance(values[f.name], list):
            values[f.name] = tuple(values[f.name])
    return cls(**values)


def config_from_dict(values: dict[str, Any]) -> EncoderTrainConfig:
    """:class:`EncoderTrainConfig` from a plain dict (the resolved Hydra config); unknown keys raise
    ``TypeError`` naming the valid ones."""
    values = dict(values)
    data = dict(values.pop("data", None) or {})
    build_if_missing = bool(data.pop("build_if_missing", False))
    overwrite = bool(data.pop("overwrite", False))
    sub = {
        "objective": (ObjectiveConfig, "objective"),
        "optim": (OptimConfig, "optim"),
        "schedule": (ScheduleConfig, "schedule"),
        "eval": (EvalConfig, "eval"),
        "log": (LogConfig, "log"),
    }
    built = {name: _build(cls, values.pop(name, None), where) for name, (cls, where) in sub.items()}
    encoder = dict(values.pop("encoder", None) or {})
    top = _build(EncoderTrainConfig, {k: v for k, v in values.items()}, "train_encoder")
    return dataclasses.replace(
        top, data=data_config_from_dict(data), build_if_missing=build_if_missing, overwrite_data=overwrite,
        encoder=encoder, **built,
    ).validate()




# ----------------------------------------------------------------------------- model pieces
class StandardizedEncoder(nn.Module):
    """A :class:`~prism_rl.models.PrismEncoder` behind a fixed per-feature standardisation.

    ``forward(history [*, A, T, F], mask [*, A, T]) -> z [*, A, D]`` feeds the inner encoder
    ``(history - mean) / std``: raw local-frame positions span metres while velocities are tenths
    of m/s, and unscaled inputs made the encoder learn stiffness several times slower (measured on
    a 1e4-sample dataset: val stiffness MAE 0.27 vs 0.24 after 5 epochs of Reg only). ``mean`` and
    ``std`` ``[F]`` come from the train split and travel in the ``state_dict``.

    Same call signature and attributes (``out_dim``, ``T``, ``config``) as ``PrismEncoder``, so
    ``StyleEncoder`` takes it as is. :meth:`reconstruct` returns histories in the input units
    (metres, m/s); :meth:`reconstruct_standardized` the standardised ones the loss compares.
    """

    def __init__(self, encoder: nn.Module, mean: torch.Tensor | None = None, std: torch.Tensor | None = None):
        super().__init__()
        f = encoder.config.in_features
        mean = torch.zeros(f) if mean is None else torch.as_tensor(mean, dtype=torch.float32)
        std = torch.ones(f) if std is None else torch.as_tensor(std, dtype=torch.float32)
        if mean.shape != (f,) or std.shape != (f,):
            raise ValueError(f"StandardizedEncoder: mean and std must be [{f}], got {tuple(mean.shape)} and {tuple(std.shape)}")
        if not bool((std > 0).all()):
            raise ValueError(f"StandardizedEncoder: std must be > 0, got {std.tolist()}")
        self.encoder = encoder
        self.register_buffer("mean", mean.clone())
        self.register_buffer("std", std.clone())
        self.out_dim = encoder.out_dim
        self.T = encoder.T
        self.config = encoder.config

    def standardize(self, history: torch.Tensor) -> torch.Tensor:
        """``[..., F]`` input units -> standardised units."""
        return (history - self.mean) / self.std

    def forward(self, history: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.encoder(self.standardize(history), mask)

    def reconstruct_standardized(self, z: torch.Tensor) -> torch.Tensor:
        """``z [*, D]`` -> reconstructed history ``[*, T, F]`` in standardised units."""
        return self.encoder.reconstruct(z)

    def reconstruct(self, z: torch.Tensor) -> torch.Tensor:
        """``z [*, D]`` -> reconstructed history ``[*, T, F]`` in input units (metres, m/s)."""
        return self.encoder.reconstruct(z) * self.std + self.mean

    def regress(self, z: torch.Tensor) -> torch.Tensor:
        """``z [*, D]`` -> stiffness ``[*]`` in ``[0, 1]``."""
        return self.encoder.regress(z)


def feature_statistics(data: InteractionFrames) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and std ``[F]`` of every valid frame of every agent slot of ``data`` (float64 sums)."""
    frames = data.frames
    x = frames["history"][frames["history_mask"]].double()  # [V, F]
    if x.shape[0] < 2:
        raise ValueError("feature_statistics: needs at least 2 valid frames")
    std = x.std(dim=0).clamp_min(1e-6)
    return x.mean(dim=0).float(), std.float()


def make_encoder(cfg: EncoderTrainConfig, mean: torch.Tensor | None = None, std: torch.Tensor | None = None) -> StandardizedEncoder:
    """A fresh :class:`StandardizedEncoder` (``T`` = ``data.history``)."""
    from prism_rl.models import PrismEncoder, PrismEncoderConfig

    values = dict(cfg.encoder)
    values["T"] = cfg.data.history
    return StandardizedEncoder(PrismEncoder(PrismEncoderConfig(**values)), mean, std)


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


# ----------------------------------------------------------------------------- checkpoints
def _save_atomic(obj: Any, path: Path) -> None:
    atomic_torch_save(path, obj)


def _plain(obj: Any) -> Any:
    """Config values as JSON/``weights_only``-safe builtins (tuples -> lists)."""
    if dataclasses.is_dataclass(obj):
        obj = dataclasses.asdict(obj)
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """``torch.load(path, weights_only=True)`` of a checkpoint written by :func:`train`; keys:
    ``format``, ``encoder_config``, ``state_dict`` (of a :class:`StandardizedEncoder`),
    ``feature_mean``, ``feature_std``, ``train_config``, ``epoch``, ``val_metrics``."""
    ckpt = torch.load(path, map_location=map_location, weights_only=True)
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a prism-rl encoder checkpoint (format {CHECKPOINT_FORMAT})")
    return ckpt


def load_encoder(path: str | Path, map_location: str | torch.device = "cpu"):
    """The trained, frozen encoder of a checkpoint: a :class:`StandardizedEncoder` around the
    :class:`~prism_rl.models.PrismEncoder` (``eval()``, ``requires_grad=False``), ready for
    ``StyleEncoder(load_encoder(path))`` or ``prism_transforms(load_encoder(path))``."""
    from prism_rl.models import PrismEncoder, PrismEncoderConfig

    ckpt = load_checkpoint(path, map_location)
    values = dict(ckpt["encoder_config"])
    for k, v in values.items():
        if isinstance(v, list):
            values[k] = tuple(v)
    encoder = StandardizedEncoder(PrismEncoder(PrismEncoderConfig(**values)))
    encoder.load_state_dict(ckpt["state_dict"])
    encoder.eval()
    encoder.requires_grad_(False)
    return encoder


# ----------------------------------------------------------------------------- training
def _load_data(cfg: EncoderTrainConfig) -> dict[str, InteractionFrames]:
    path = Path(cfg.data.path)
    if cfg.overwrite_data or (cfg.build_if_missing and not (path / "meta.json").exists()):
        build_dataset(cfg.data, overwrite=cfg.overwrite_data)
    return load_dataset(path, expected=cfg.data)


def _subset_targets(out: dict[str, torch.Tensor], limit: int, seed: int) -> dict[str, torch.Tensor]:
    idx = evaluation_subset(out["z"].shape[0], limit, seed)
    return {"z": out["z"][idx], "mu": out["mu"][idx]}


def train(cfg: EncoderTrainConfig, data: dict[str, InteractionFrames] | None = None) -> dict[str, Any]:
    """Train one Table 1 row; return the summary written to ``metrics.json``.

    ``data`` (``{"train", "val", "test"}`` splits) skips loading from ``cfg.data.path`` (tests).
    """
    from tqdm.auto import tqdm

    cfg.validate()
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
            raise KeyError(f"train: data lacks the {name!r} split")
        if data[name].num_targets < 3:
            raise ValueError(f"train: the {name} split has {data[name].num_targets} targets; at least 3 needed")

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
    writer = None
    if cfg.log.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(log_dir=str(out_dir / "tb"))
    generator = torch.Generator().manual_seed(cfg.seed)
    ckpt_path = out_dir / CHECKPOINT_NAME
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
            for batch in data["train"].batches(cfg.batch_frames, shuffle=True, generator=generator):
                batch = batch.to(device)
                if int(batch["target"].sum()) < 2:
                    bar.update(1)
                    continue
                total, terms, _ = forward_batch(encoder, loss, batch, cfg.recon_units)
                optimizer.zero_grad(set_to_none=True)
                total.backward()
                if cfg.optim.grad_clip is not None:
                    grad_norm = torch.nn.utils.clip_grad_norm_(encoder.parameters(), cfg.optim.grad_clip)
                else:
                    grad_norm = None
                optimizer.step()
                scheduler.step()
                step += 1
                if writer is not None and step % cfg.log.every_steps == 0:
                    for k, v in terms.items():
                        writer.add_scalar(f"train/{k}", float(v.detach()), step)
                    writer.add_scalar("train/lr", optimizer.param_groups[0]["lr"], step)
                    if grad_norm is not None:
                        writer.add_scalar("train/grad_norm", float(grad_norm), step)
                bar.set_postfix({k: f"{float(v.detach()):.3f}" for k, v in terms.items() if k in TERMS or k == "total"})
                bar.update(1)
            bar.close()
            train_seconds += time.perf_counter() - t_epoch
            val_metrics, _ = evaluate(encoder, loss, data["val"], cfg, device, cfg.batch_frames)
            val_objective = val_metrics["loss/objective"]
            if writer is not None:
                for k, v in val_metrics.items():
                    writer.add_scalar(f"val/{k}", v, epoch + 1)
            history.append({"epoch": epoch + 1, "step": step, **val_metrics})
            if val_objective < best_val:
                best_val, best_epoch = val_objective, epoch + 1
                _save_atomic(
                    {
                        "format": CHECKPOINT_FORMAT,
                        "encoder_config": _plain(encoder.config),
                        "feature_mean": encoder.mean.detach().cpu().tolist(),
                        "feature_std": encoder.std.detach().cpu().tolist(),
                        "state_dict": {k: v.detach().cpu() for k, v in encoder.state_dict().items()},
                        "train_config": _plain(cfg),
                        "epoch": epoch + 1,
                        "val_metrics": val_metrics,
                    },
                    ckpt_path,
                )

        # --- test the best checkpoint
        best = load_checkpoint(ckpt_path, map_location=device)
        encoder.load_state_dict(best["state_dict"])
        train_out = embed(encoder, loss, data["train"], cfg.eval.batch_frames, device, cfg.recon_units)
        probe_train = _subset_targets(train_out, cfg.eval.probe_train_max, cfg.eval.subset_seed)
        test_metrics, test_out = evaluate(
            encoder, loss, data["test"], cfg, device, cfg.batch_frames, probe_train=probe_train
        )
        subset = test_out["subset"]
        _save_atomic(
            {"z": test_out["z"][subset].contiguous(), "mu": test_out["mu"][subset].contiguous(), "index": subset},
            out_dir / "test_embeddings.pt",
        )
        summary = {
            "row": cfg.objective.name,
            "label": cfg.objective.label,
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
                z_proj = test_out["z"][subset][:n_proj]
                mu_proj = test_out["mu"][subset][:n_proj]
                writer.add_embedding(z_proj, metadata=[f"{m:.3f}" for m in mu_proj.tolist()],
                                     global_step=step, tag="test_z")
            hparams = flatten_hparams(_plain(cfg))
            writer.add_hparams(hparams, {f"hparam/{k}": v for k, v in test_metrics.items() if math.isfinite(v)},
                               run_name="hparams")
    finally:
        if writer is not None:
            writer.close()
    return summary


# ----------------------------------------------------------------------------- Table 1 report
#: The paper's Table 1 (stiffness MAE, manifold rank rho, reconstruction ADE in m), for comparison.
PAPER_TABLE1 = {
    "recon_only": (0.248, 0.019, 0.006),
    "reg_only": (0.214, 0.038, 0.738),
    "rnc_only": (0.247, 0.162, 0.858),
    "recon_reg": (0.207, 0.043, 0.011),
    "rnc_reg": (0.219, 0.189, 0.771),
    "recon_rnc": (0.247, 0.166, 0.028),
    "full": (0.203, 0.183, 0.027),
}
#: (metric key in metrics.json, column title, better direction)
REPORT_COLUMNS = (
    ("stiffness_mae", "Stiffness MAE (head)", "lower"),
    ("probe_mae", "Stiffness MAE (linear probe)", "lower"),
    ("manifold_rank", "Manifold rank rho", "higher"),
    ("recon_ade", "Recon. ADE (m)", "lower"),
)


def collect_runs(paths: list[str | Path]) -> list[dict[str, Any]]:
    """Every ``metrics.json`` under ``paths`` (run or sweep directories), with ``run_dir`` added."""
    runs = []
    for root in paths:
        root = Path(root)
        files = [root / "metrics.json"] if (root / "metrics.json").exists() else sorted(root.rglob("metrics.json"))
        for f in files:
            summary = json.loads(f.read_text())
            summary["run_dir"] = str(f.parent)
            runs.append(summary)
    if not runs:
        raise FileNotFoundError(f"no metrics.json under {', '.join(map(str, paths))}")
    return runs


def aggregate(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per Table 1 row (paper order, then any other row names): seeds and mean / sample std
    (``ddof=1``; 0 with one seed) of every :data:`REPORT_COLUMNS` metric on the test split."""
    by_row: dict[str, list[dict[str, Any]]] = {}
    for r in runs:
        by_row.setdefault(r["row"], []).append(r)
    order = [r for r in OBJECTIVE_ROWS if r in by_row] + sorted(set(by_row) - set(OBJECTIVE_ROWS))
    table = []
    for row in order:
        rs = sorted(by_row[row], key=lambda r: r["seed"])
        entry: dict[str, Any] = {"row": row, "label": rs[0].get("label", row), "seeds": [r["seed"] for r in rs]}
        for key, _, _ in REPORT_COLUMNS:
            values = torch.tensor([r["test"][key] for r in rs if key in r["test"]], dtype=torch.float64)
            if values.numel() == 0:
                entry[key] = (math.nan, math.nan)
            else:
                std = float(values.std(unbiased=True)) if values.numel() > 1 else 0.0
                entry[key] = (float(values.mean()), std)
        entry["train_minutes"] = sum(r["seconds"]["total"] for r in rs) / len(rs) / 60.0
        table.append(entry)
    return table


def _fmt(mean_std: tuple[float, float], digits: int = 3) -> str:
    m, s = mean_std
    return "n/a" if math.isnan(m) else f"{m:.{digits}f} ± {s:.{digits}f}"


def table_markdown(table: list[dict[str, Any]]) -> str:
    head = "| Configuration | seeds | " + " | ".join(t for _, t, _ in REPORT_COLUMNS) + " | paper MAE / rho / ADE |"
    sep = "|---|---|" + "---|" * len(REPORT_COLUMNS) + "---|"
    lines = [head, sep]
    for e in table:
        paper = PAPER_TABLE1.get(e["row"])
        paper_s = " / ".join(f"{v:.3f}" for v in paper) if paper else "-"
        cells = " | ".join(_fmt(e[k]) for k, _, _ in REPORT_COLUMNS)
        lines.append(f"| {e['label']} | {len(e['seeds'])} | {cells} | {paper_s} |")
    return "\n".join(lines) + "\n"


def table_csv(table: list[dict[str, Any]]) -> str:
    cols = ["row", "label", "seeds"] + [f"{k}_{s}" for k, _, _ in REPORT_COLUMNS for s in ("mean", "std")]
    cols += ["paper_mae", "paper_rho", "paper_ade", "train_minutes"]
    lines = [",".join(cols)]
    for e in table:
        vals = [e["row"], f'"{e["label"]}"', ";".join(map(str, e["seeds"]))]
        for k, _, _ in REPORT_COLUMNS:
            vals += [f"{e[k][0]:.6f}", f"{e[k][1]:.6f}"]
        vals += [f"{v:.3f}" for v in PAPER_TABLE1.get(e["row"], (math.nan,) * 3)]
        vals.append(f"{e['train_minutes']:.2f}")
        lines.append(",".join(vals))
    return "\n".join(lines) + "\n"


def table_latex(table: list[dict[str, Any]]) -> str:
    cols = "l" + "c" * len(REPORT_COLUMNS)
    lines = [
        "\\begin{tabular}{" + cols + "}",
        "\\toprule",
        "Configuration & " + " & ".join(t.replace("rho", "$\\rho$") for _, t, _ in REPORT_COLUMNS) + " \\\\",
        "\\midrule",
    ]
    for e in table:
        cells = " & ".join(_fmt(e[k]).replace("±", "$\\pm$") for k, _, _ in REPORT_COLUMNS)
        lines.append(f"{e['label']} & {cells} \\\\")
    lines += ["\\bottomrule", "\\end{tabular}"]
    return "\n".join(lines) + "\n"


def tsne_figure(panels: list[tuple[str, torch.Tensor, torch.Tensor]], perplexity: float = 30.0, seed: int = 0):
    """One t-SNE panel per ``(title, z [N, D], mu [N])``, coloured by mu on one 0-1 scale
    (blue: aggressive, red: cautious). Needs scikit-learn and matplotlib. Returns the figure."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from sklearn.manifold import TSNE
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError(f"the t-SNE figure needs matplotlib and scikit-learn ({err}); pip install matplotlib scikit-learn") from err
    cols = min(4, len(panels))
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.2 * rows), squeeze=False)
    scatter = None
    for ax, (title, z, mu) in zip(axes.flat, panels):
        z = z.detach().double().numpy()
        perp = min(perplexity, max((z.shape[0] - 1) / 3.0, 1.0))
        xy = TSNE(n_components=2, perplexity=perp, init="pca", random_state=seed).fit_transform(z)
        scatter = ax.scatter(xy[:, 0], xy[:, 1], c=mu.numpy(), cmap="coolwarm", vmin=0.0, vmax=1.0, s=3, linewidths=0)
        ax.set_title(title, fontsize=10)
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    if scatter is not None:
        fig.colorbar(scatter, ax=axes.ravel().tolist(), shrink=0.8, label="stiffness mu (0 aggressive, 1 cautious)")
    return fig


def write_report(
    run_paths: list[str | Path], out_dir: str | Path, tsne_seed: int = 0, perplexity: float = 30.0,
    tsne_samples: int = 2000, tensorboard_dir: str | Path | None = None, figure: bool = True,
) -> dict[str, Path]:
    """Table 1 (Markdown, CSV, LaTeX; mean ± std over seeds) and the t-SNE figure (PNG, and into
    TensorBoard at ``tensorboard_dir``) from the runs under ``run_paths``. Returns the written files."""
    import io

    runs = collect_runs(run_paths)
    table = aggregate(runs)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    for name, text in (("table1.md", table_markdown(table)), ("table1.csv", table_csv(table)), ("table1.tex", table_latex(table))):
        atomic_write_bytes(out / name, text.encode())
        written[name] = out / name
    fig = None
    if figure:
        panels = []
        for e in table:
            rs = [r for r in runs if r["row"] == e["row"]]
            run = next((r for r in rs if r["seed"] == tsne_seed), min(rs, key=lambda r: r["seed"]))
            emb = torch.load(Path(run["run_dir"]) / "test_embeddings.pt", weights_only=True)
            panels.append((e["label"], emb["z"][:tsne_samples], emb["mu"][:tsne_samples]))
        fig = tsne_figure(panels, perplexity=perplexity, seed=tsne_seed)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=150, bbox_inches="tight")
        atomic_write_bytes(out / "tsne.png", buf.getvalue())
        written["tsne.png"] = out / "tsne.png"
    if tensorboard_dir is not None:
        from torch.utils.tensorboard import SummaryWriter

        with SummaryWriter(log_dir=str(tensorboard_dir)) as writer:
            writer.add_text("table1", table_markdown(table))
            if fig is not None:
                writer.add_figure("table1/tsne", fig)
    if fig is not None:
        import matplotlib.pyplot as plt

        plt.close(fig)
    return written


def report_main(argv: list[str] | None = None) -> None:
    """``prism-encoder-report RUNS... [--out docs/table1]``: Table 1 and the t-SNE figure."""
    import argparse

    parser = argparse.ArgumentParser(prog="prism-encoder-report", description=report_main.__doc__)
    parser.add_argument("runs", nargs="+", help="run or sweep directories holding metrics.json files")
    parser.add_argument("--out", default="docs/table1", help="output directory (default: docs/table1)")
    parser.add_argument("--tsne-seed", type=int, default=0, help="seed whose runs the figure shows, and t-SNE's seed")
    parser.add_argument("--perplexity", type=float, default=30.0)
    parser.add_argument("--tsne-samples", type=int, default=2000, help="test points per panel")
    parser.add_argument("--tensorboard", default=None, help="TensorBoard log dir for the figure (default: RUNS[0]/report_tb)")
    parser.add_argument("--no-figure", action="store_true", help="tables only")
    args = parser.parse_args(argv)
    tb_dir = args.tensorboard if args.tensorboard is not None else str(Path(args.runs[0]) / "report_tb")
    written = write_report(args.runs, args.out, tsne_seed=args.tsne_seed, perplexity=args.perplexity,
                           tsne_samples=args.tsne_samples, tensorboard_dir=tb_dir, figure=not args.no_figure)
    print((Path(args.out) / "table1.md").read_text())
    print("wrote " + ", ".join(str(p) for p in written.values()) + f"; TensorBoard: {tb_dir}")


# ----------------------------------------------------------------------------- entry point
def main() -> None:
    """``prism-train-encoder``: Hydra entry point (``conf/train_encoder.yaml``)."""
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import DictConfig, OmegaConf

    @hydra.main(config_path=str(CONF_DIR), config_name="train_encoder", version_base="1.3")
    def _run(conf: DictConfig) -> float:
        values = OmegaConf.to_container(conf, resolve=True)
        values["out_dir"] = HydraConfig.get().runtime.output_dir
        cfg = config_from_dict(values)
        summary = train(cfg)
        test = summary["test"]
        print(json.dumps({"row": summary["row"], "seed": summary["seed"], **test}, indent=2))
        return float(test["loss/objective"])

    _run()


if __name__ == "__main__":
    import sys

    if len(sys.argv) > 1 and sys.argv[1] == "report":
        report_main(sys.argv[2:])
    else:
        main()
