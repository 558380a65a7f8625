"""Statistics of the style vector ``z`` that an encoder checkpoint carries: ``prism-rl encoder-stats``.

The PRISM policy with ``policy.input_scaling=standard`` standardises each of the ``D`` dimensions of
``z`` before its learnt projection (:meth:`prism_rl.models.height.HeightEmbedding.set_style_statistics`):
between humans ``z`` varies far less than the geometry of a row does, so unscaled it reaches the
policy as a near-constant. The mean and standard deviation come from the encoder's own training split
(every target window of the phase-1 dataset, eval mode), so they are a property of the encoder, stored
beside its weights:

- ``style_mean``, ``style_std``: ``[D]`` lists;
- ``style_stats``: where they come from (``dataset``, ``split``, ``targets``).

``prism-train-encoder`` writes them into every new ``checkpoint_best.pt``; a checkpoint without them
gets them from ``prism-rl encoder-stats CHECKPOINT`` (its dataset rebuilt first where it is gone:
``prism-build-interactions`` with the data config the checkpoint records). The weights are left as they
are, so policies trained with the encoder still match it (their signature is the weights' digest).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import torch

__all__ = ["STYLE_KEYS", "style_statistics", "with_style_statistics", "checkpoint_style_statistics",
           "add_style_statistics", "main"]

STYLE_KEYS = ("style_mean", "style_std")
#: floor of a dimension's standard deviation (a dimension that never varies is centred, not blown up)
MIN_STD = 1e-6


@torch.no_grad()
def style_statistics(encoder: torch.nn.Module, frames, batch_frames: int = 256) -> tuple[torch.Tensor, torch.Tensor, int]:
    """Per-dimension mean and std ``[D]`` of the encoder's ``z`` over every target of ``frames``
    (:class:`prism_rl.data.InteractionFrames`), in eval mode; returns ``(mean, std, targets)``."""
    was_training = encoder.training
    encoder.eval()
    device = next(encoder.parameters()).device
    total = sq = None
    count = 0
    try:
        for batch in frames.batches(batch_frames, shuffle=False):
            batch = batch.to(device)
            z = encoder(batch["history"], batch["history_mask"])[batch["target"]].to(torch.float64)  # [B, D]
            total = z.sum(0) if total is None else total + z.sum(0)
            sq = (z * z).sum(0) if sq is None else sq + (z * z).sum(0)
            count += z.shape[0]
    finally:
        encoder.train(was_training)
    if count < 2:
        raise ValueError(f"style statistics need >= 2 target windows, the split has {count}")
    mean = total / count
    var = (sq / count - mean * mean).clamp_min(0.0) * count / (count - 1)
    return mean.float(), var.sqrt().clamp_min(MIN_STD).float(), count


def with_style_statistics(payload: dict[str, Any], mean: torch.Tensor, std: torch.Tensor, source: dict[str, Any]
                          ) -> dict[str, Any]:
    """``payload`` (an encoder checkpoint's entries) with the statistics added."""
    return {**payload, "style_mean": mean.tolist(), "style_std": std.tolist(), "style_stats": dict(source)}


def checkpoint_style_statistics(path: str | Path) -> tuple[torch.Tensor, torch.Tensor]:
    """``(mean, std)`` ``[D]`` stored in encoder checkpoint ``path``.

    Raises:
        ValueError: the checkpoint has none, naming the command that adds them.
    """
    from prism_rl.train.checkpoint import load_encoder_checkpoint

    ckpt = load_encoder_checkpoint(path)
    if not all(isinstance(ckpt.get(k), (list, tuple)) for k in STYLE_KEYS):
        raise ValueError(f"encoder checkpoint {path} has no style statistics (style_mean, style_std), which "
                         f"policy.input_scaling=standard needs for z: add them with `prism-rl encoder-stats {path}`")
    return torch.tensor(ckpt["style_mean"], dtype=torch.float32), torch.tensor(ckpt["style_std"], dtype=torch.float32)


def add_style_statistics(checkpoint: str | Path, dataset: str | Path | None = None, out: str | Path | None = None,
                         force: bool = False, batch_frames: int = 256) -> Path:
    """Compute the statistics on the training split of the checkpoint's dataset and write the checkpoint
    with them to ``out`` (default: in place, atomically; weights and other entries unchanged).

    Args:
        dataset: the phase-1 dataset (default: the one the checkpoint records, ``train_config.data.path``),
            checked against the checkpoint's data config.
        force: replace statistics the checkpoint already has.

    Raises:
        FileExistsError: the checkpoint has statistics and ``force`` is False, or ``out`` exists.
        FileNotFoundError: no dataset where it is looked for (the message says how to build it).
    """
    from prism_rl.data.interactions import config_from_dict, load_dataset
    from prism_rl.train.checkpoint import load_encoder, load_encoder_checkpoint, save_checkpoint

    checkpoint = Path(checkpoint)
    payload = load_encoder_checkpoint(checkpoint)
    if payload.get("model", "prism") != "prism":
        raise ValueError(f"{checkpoint} is a {payload.get('model')!r} encoder; style statistics are for PRISM's")
    if any(k in payload for k in STYLE_KEYS) and not force:
        raise FileExistsError(f"{checkpoint} already has style statistics ({payload.get('style_stats')}); "
                              "pass --force to recompute them")
    target = Path(out) if out is not None else checkpoint
    if out is not None and target.exists():
        raise FileExistsError(f"--out {target} exists; choose another path (nothing is overwritten)")
    data_cfg = (payload.get("train_config") or {}).get("data")
    if dataset is None and not data_cfg:
        raise ValueError(f"{checkpoint} records no dataset: pass --dataset DIR")
    dataset = Path(dataset if dataset is not None else data_cfg["path"])
    if not dataset.exists():
        raise FileNotFoundError(
            f"dataset {dataset} (the encoder's training data) does not exist: rebuild it with prism-build-interactions "
            "and the data config the checkpoint records (e.g. `prism-build-interactions regime=paper` for the "
            "paper-regime encoder), or pass --dataset DIR")
    expected = config_from_dict({**data_cfg, "path": str(dataset)}) if data_cfg else None
    frames = load_dataset(dataset, splits=("train",), expected=expected)["train"]
    encoder = load_encoder(checkpoint)
    mean, std, count = style_statistics(encoder, frames, batch_frames)
    source = {"dataset": str(dataset), "split": "train", "targets": count}
    save_checkpoint(target, with_style_statistics(payload, mean, std, source))
    return target


def main(argv: list[str] | None = None) -> int:
    """``prism-rl encoder-stats CHECKPOINT [--dataset DIR] [--out PATH] [--force]``."""
    ap = argparse.ArgumentParser(prog="prism-rl encoder-stats", description=(
        "Add the per-dimension mean and std of z over the encoder's training split to an encoder checkpoint "
        "(what policy.input_scaling=standard standardises z with)."))
    ap.add_argument("checkpoint", help="a PRISM encoder checkpoint (checkpoint_best.pt)")
    ap.add_argument("--dataset", default=None, help="phase-1 dataset (default: the one the checkpoint records)")
    ap.add_argument("--out", default=None, help="write here instead of in place (must not exist)")
    ap.add_argument("--force", action="store_true", help="recompute statistics the checkpoint already has")
    ap.add_argument("--batch-frames", type=int, default=256)
    args = ap.parse_args(argv)
    from prism_rl.train.checkpoint import CheckpointError

    try:
        path = add_style_statistics(args.checkpoint, args.dataset, args.out, args.force, args.batch_frames)
    except (CheckpointError, ValueError, FileExistsError, FileNotFoundError) as err:
        print(f"prism-rl encoder-stats: error: {err}", file=sys.stderr)
        return 2
    print(f"style statistics written to {path}")  # the command's output: what it wrote (stdout)
    return 0
