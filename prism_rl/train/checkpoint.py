"""Every torch artefact prism-rl saves and loads, in one place.

Written atomically (:func:`prism_rl.io.atomic_torch_save`: a reader never sees a torn file), read
with ``torch.load(..., weights_only=True)`` (plain tensors and builtins only, never pickled code):

- policy checkpoints (``prism-train``: ``<run>/checkpoints/last.pt`` and ``final.pt``): format and
  version, the entries evaluation needs (:data:`POLICY_ENTRIES`), :func:`slim_payload` copies
  without the training-only state, the signature that refuses another variant / encoder / network
  (:func:`check_signature`, :func:`encoder_signature`), :func:`load_policy` for evaluation;
- encoder checkpoints (``prism-train-encoder``: ``checkpoint_best.pt``): :func:`encoder_payload`,
  :func:`load_encoder_checkpoint`, and :func:`load_encoder`, the frozen encoder ``StyleEncoder`` takes;
- plain tensor files (``test_embeddings.pt``): :func:`save_checkpoint` / :func:`load_tensors`.

What a checkpoint *holds* (model, optimiser, counters, RNG states) is the trainer's business
(:meth:`prism_rl.train.ppo.PolicyTrainer.save`); how it is written, read and checked is this module's.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from prism_rl.io import atomic_torch_save
from prism_rl.models.height import HeightActorCritic, HeightConfig
from prism_rl.models.t4p import T4PConfig, T4PEncoder

__all__ = [
    "CheckpointError",
    "POLICY_FORMAT",
    "POLICY_VERSION",
    "POLICY_ENTRIES",
    "ENCODER_FORMAT",
    "save_checkpoint",
    "load_tensors",
    "load_policy_checkpoint",
    "slim_payload",
    "check_signature",
    "encoder_signature",
    "load_policy",
    "plain_config",
    "encoder_payload",
    "load_encoder_checkpoint",
    "load_encoder",
]

POLICY_FORMAT = "prism-rl/policy-checkpoint"
POLICY_VERSION = 1
#: the entries :func:`load_policy_checkpoint` requires: what evaluation reads (the rest resumes training)
POLICY_ENTRIES = ("signature", "model", "config", "counters")
ENCODER_FORMAT = 1


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read safely or does not fit this run."""


# ================================================================================= any artefact
def save_checkpoint(path: str | os.PathLike, payload: Mapping[str, Any]) -> Path:
    """Write ``payload`` atomically (:func:`prism_rl.io.atomic_torch_save`); returns the path."""
    return atomic_torch_save(path, dict(payload))


def load_tensors(path: str | os.PathLike, map_location: str | torch.device | None = None) -> Any:
    """``torch.load(path, weights_only=True)``: tensors and builtins, never pickled code."""
    return torch.load(path, map_location=map_location, weights_only=True)


# ============================================================================ policy checkpoints
def load_policy_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a policy checkpoint with ``torch.load(weights_only=True)``; refuse anything else."""
    path = Path(path)
    try:
        payload = load_tensors(path, map_location)
    except (pickle.UnpicklingError, RuntimeError, EOFError, AttributeError, ValueError, TypeError) as err:
        raise CheckpointError(
            f"refusing to load {path}: not a plain-tensor checkpoint (torch.load weights_only=True failed: "
            f"{str(err).splitlines()[0] if str(err) else type(err).__name__})") from err
    if not isinstance(payload, dict) or payload.get("format") != POLICY_FORMAT:
        raise CheckpointError(f"refusing to load {path}: not a prism-rl policy checkpoint "
                              f"(expected format {POLICY_FORMAT!r})")
    if payload.get("version") != POLICY_VERSION:
        raise CheckpointError(f"refusing to load {path}: checkpoint version {payload.get('version')!r}, "
                              f"this code reads version {POLICY_VERSION}")
    for name in POLICY_ENTRIES:
        if name not in payload:
            raise CheckpointError(f"refusing to load {path}: entry {name!r} missing")
    return payload


def slim_payload(payload: Mapping[str, Any]) -> dict[str, Any]:
    """A loaded checkpoint without its training-only state (optimiser, scheduler, RNGs, episode
    window): what evaluation reads, about a third of the size; :func:`load_policy_checkpoint` accepts it."""
    return {k: payload[k] for k in ("format", "version", *POLICY_ENTRIES)}


def check_signature(saved: Mapping[str, Any], current: Mapping[str, Any], path: Path) -> None:
    """Refuse a checkpoint written by another policy variant / encoder size / network config."""
    for name, what in (("variant", "policy variant"), ("style_dim", "encoder style size D"),
                       ("encoder", "encoder"), ("action_head", "action head")):
        if saved.get(name) != current.get(name):
            raise CheckpointError(
                f"refusing to load {path}: it was written with {what} {saved.get(name)!r}, this run uses "
                f"{current.get(name)!r}. Use the matching policy/encoder, or another run_name.")
    if saved.get("config") != current.get("config"):
        diff = sorted(k for k in set(saved["config"]) | set(current["config"])
                      if saved["config"].get(k) != current["config"].get(k))
        raise CheckpointError(f"refusing to load {path}: policy network config differs in {diff}")


def encoder_signature(encoder: torch.nn.Module | None) -> dict[str, Any] | None:
    """Config and weight digest of the frozen encoder (``None`` without one)."""
    if encoder is None:
        return None
    digest = hashlib.sha256()
    for name, tensor in sorted(encoder.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    cfg = getattr(encoder, "config", None)
    cfg = dataclasses.asdict(cfg) if cfg is not None and hasattr(cfg, "__dataclass_fields__") else None
    return {"config": cfg, "sha256": digest.hexdigest()}


def load_policy(path: str | os.PathLike, map_location: str | torch.device = "cpu",
                action_spec=None) -> tuple[HeightActorCritic, dict[str, Any]]:
    """Rebuild the trained network from a checkpoint (for evaluation): ``(net, payload)``."""
    payload = load_policy_checkpoint(path, map_location)
    net = HeightActorCritic(HeightConfig.from_dict(payload["signature"]["config"]), action_spec)
    net.load_state_dict(payload["model"])
    return net.to(map_location), payload


# =========================================================================== encoder checkpoints
def plain_config(obj: Any) -> Any:
    """Config values as JSON/``weights_only``-safe builtins (dataclasses -> dicts, tuples -> lists)."""
    if dataclasses.is_dataclass(obj):
        obj = dataclasses.asdict(obj)
    if isinstance(obj, dict):
        return {str(k): plain_config(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain_config(v) for v in obj]
    return obj


def encoder_payload(encoder, train_config: Any, epoch: int, val_metrics: Mapping[str, float]) -> dict[str, Any]:
    """What ``checkpoint_best.pt`` holds: ``format``, ``model`` (``"prism"``, or ``"t4p"`` for a
    :class:`~prism_rl.models.t4p.T4PEncoder`; absent in older checkpoints: ``"prism"``),
    ``encoder_config``, ``state_dict`` (on the CPU), ``train_config``, ``epoch``, ``val_metrics``,
    and for PRISM's :class:`~prism_rl.models.StandardizedEncoder` ``feature_mean`` and
    ``feature_std`` (``[F]`` lists; T4P's input scales are buffers of its ``state_dict``)."""
    t4p = isinstance(encoder, T4PEncoder)
    payload = {
        "format": ENCODER_FORMAT,
        "model": "t4p" if t4p else "prism",
        "encoder_config": plain_config(encoder.config),
        "state_dict": {k: v.detach().cpu() for k, v in encoder.state_dict().items()},
        "train_config": plain_config(train_config),
        "epoch": epoch,
        "val_metrics": val_metrics,
    }
    if not t4p:
        payload["feature_mean"] = encoder.mean.detach().cpu().tolist()
        payload["feature_std"] = encoder.std.detach().cpu().tolist()
    return payload


def load_encoder_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """``torch.load(path, weights_only=True)`` of a checkpoint written by
    :func:`prism_rl.train.encoder.train` (the keys of :func:`encoder_payload`)."""
    ckpt = load_tensors(path, map_location)
    if not isinstance(ckpt, dict) or ckpt.get("format") != ENCODER_FORMAT:
        raise ValueError(f"{path} is not a prism-rl encoder checkpoint (format {ENCODER_FORMAT})")
    return ckpt


def load_encoder(path: str | Path, map_location: str | torch.device = "cpu"):
    """The trained, frozen encoder of a checkpoint: a :class:`~prism_rl.models.StandardizedEncoder`
    around the :class:`~prism_rl.models.PrismEncoder` (``eval()``, ``requires_grad=False``), ready for
    ``StyleEncoder(load_encoder(path))`` or ``prism_transforms(load_encoder(path))``; for a
    ``model=t4p`` checkpoint the frozen :class:`~prism_rl.models.t4p.T4PEncoder` (same contract)."""
    from prism_rl.models import PrismEncoder, PrismEncoderConfig, StandardizedEncoder

    ckpt = load_encoder_checkpoint(path, map_location)
    values = dict(ckpt["encoder_config"])
    for k, v in values.items():
        if isinstance(v, list):
            values[k] = tuple(v)
    if ckpt.get("model", "prism") == "t4p":
        encoder = T4PEncoder(T4PConfig(**values))
    else:
        encoder = StandardizedEncoder(PrismEncoder(PrismEncoderConfig(**values)))
    encoder.load_state_dict(ckpt["state_dict"])
    encoder.eval()
    encoder.requires_grad_(False)
    return encoder
