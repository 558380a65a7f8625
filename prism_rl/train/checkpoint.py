"""Every torch artefact prism-rl saves and loads, in one place.

Written atomically (:func:`prism_rl.io.atomic_torch_save`: a reader never sees a torn file) with a
content checksum (``content_sha256``: :func:`prism_rl.io.content_sha256` of everything else in the
file), read with ``torch.load(..., weights_only=True)`` (plain tensors and builtins only, never pickled
code) and the checksum verified when the file has one; a file without one (written before it
existed: the published ``docs/results*/checkpoints/``) is checked against the sha256 of its bytes in
the folder's :data:`MANIFEST_NAME` (``sha256sum`` format, :func:`write_manifest`) when it is listed
there; policy and encoder weights must be finite. Every failure to load is a :class:`CheckpointError` naming
the file and the cause:

- policy checkpoints (``prism-train``: ``<run>/checkpoints/last.pt`` and ``final.pt``): format and
  version, the entries evaluation needs (:data:`POLICY_ENTRIES`; the ``evaluation`` record,
  :data:`EVALUATION_ENTRY`, when the trainer wrote one), :func:`slim_payload` copies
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
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from prism_rl.io import atomic_torch_save, atomic_write_text, content_sha256, file_sha256
from prism_rl.models.height import HeightActorCritic, HeightConfig
from prism_rl.models.t4p import T4PConfig, T4PEncoder

__all__ = [
    "CheckpointError",
    "CHECKSUM_KEY",
    "MANIFEST_NAME",
    "check_manifest",
    "write_manifest",
    "POLICY_FORMAT",
    "POLICY_VERSION",
    "POLICY_ENTRIES",
    "EVALUATION_ENTRY",
    "ENCODER_FORMAT",
    "save_checkpoint",
    "load_tensors",
    "load_policy_checkpoint",
    "slim_payload",
    "check_signature",
    "check_finite",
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
#: the optional entry that records what evaluation needs to rebuild the policy's env wrapper (variant,
#: seeds, env mapping, PRISM transforms' options, input scaling, encoder path and signature:
#: :meth:`prism_rl.train.ppo.PolicyTrainer.evaluation_record`); checkpoints without it are evaluated
#: through their training ``config``
EVALUATION_ENTRY = ("evaluation",)
ENCODER_FORMAT = 1
#: the entry that holds :func:`prism_rl.io.content_sha256` of the rest of a saved payload
CHECKSUM_KEY = "content_sha256"


#: the file beside published checkpoints holding the sha256 of each (``sha256sum -c SHA256SUMS`` checks it too)
MANIFEST_NAME = "SHA256SUMS"


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read safely or does not fit this run (the message names the file)."""


def _read_manifest(manifest: Path) -> dict[str, str]:
    entries = {}
    for number, line in enumerate(manifest.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        digest, _, name = line.partition("  ")
        if len(digest) != 64 or not name or any(c not in "0123456789abcdef" for c in digest):
            raise CheckpointError(f"refusing to trust {manifest}: line {number} is not '<sha256>  <file name>' "
                                  f"({line[:80]!r})")
        entries[name.lstrip("*")] = digest
    return entries


def check_manifest(path: str | os.PathLike) -> bool:
    """Check ``path``'s bytes against its entry in the :data:`MANIFEST_NAME` of its folder; returns
    whether there was one (no manifest, or a file it does not list: nothing to check).

    Raises:
        CheckpointError: the sha256 differs (the file was modified or corrupted after it was
            published), or the manifest is malformed.
    """
    path = Path(path)
    manifest = path.parent / MANIFEST_NAME
    if not manifest.is_file():
        return False
    digest = _read_manifest(manifest).get(path.name)
    if digest is None:
        return False
    actual = file_sha256(path)
    if actual != digest:
        raise CheckpointError(f"refusing to load {path}: its sha256 {actual[:12]}... differs from the "
                              f"{digest[:12]}... listed in {manifest}: the file was modified or corrupted after "
                              "it was published")
    return True


def write_manifest(folder: str | os.PathLike, pattern: str = "*.pt") -> Path:
    """Write ``folder/SHA256SUMS`` (atomically): the sha256 of every ``pattern`` file in ``folder``."""
    folder = Path(folder)
    lines = [f"{file_sha256(p)}  {p.name}\n" for p in sorted(folder.glob(pattern)) if p.is_file()]
    return atomic_write_text(folder / MANIFEST_NAME, "".join(lines))


# ================================================================================= any artefact
def save_checkpoint(path: str | os.PathLike, payload: Mapping[str, Any]) -> Path:
    """Write ``payload`` atomically (:func:`prism_rl.io.atomic_torch_save`) with its content checksum
    (:data:`CHECKSUM_KEY`); returns the path."""
    payload = {k: v for k, v in dict(payload).items() if k != CHECKSUM_KEY}
    payload[CHECKSUM_KEY] = content_sha256(payload)
    return atomic_torch_save(path, payload)


def _cause(err: BaseException) -> str:
    """One line of why ``torch.load`` failed (torch's weights-only message is a page long)."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    useful = [line for line in lines if "Unsupported" in line or "WeightsUnpickler" in line]
    text = (useful or lines or [""])[0].split(" In PyTorch 2.6")[0]
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def load_tensors(path: str | os.PathLike, map_location: str | torch.device | None = None) -> Any:
    """``torch.load(path, weights_only=True)`` (tensors and builtins, never pickled code), its content
    checksum verified when it has one (the checksum entry is removed from the returned payload), and
    first its bytes against the folder's :data:`MANIFEST_NAME` when that lists it (:func:`check_manifest`).

    Raises:
        CheckpointError: naming ``path`` and the cause (no such file, not a plain-tensor torch file,
            a truncated or corrupted file, a checksum or manifest mismatch).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"refusing to load {path}: no such file")
    check_manifest(path)  # before reading it: its sha256 in the folder's manifest, when it is listed there
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # unpickling, zip, KeyError from a corrupted data.pkl, EOF, ...
        raise CheckpointError(
            f"refusing to load {path}: not a plain-tensor checkpoint, or a corrupted one (torch.load "
            f"weights_only=True failed: {_cause(err)})") from err
    if isinstance(payload, dict) and CHECKSUM_KEY in payload:
        stored = payload.pop(CHECKSUM_KEY)
        actual = content_sha256(payload)
        if stored != actual:
            raise CheckpointError(
                f"refusing to load {path}: content checksum mismatch (stored sha256 {str(stored)[:12]}..., "
                f"the contents hash to {actual[:12]}...): the file was modified or corrupted after it was written")
    return payload


def check_finite(tensors: Mapping[str, Any], path: Path, what: str) -> None:
    """Refuse NaN or infinite values in the floating tensors of ``tensors`` (a state dict)."""
    bad = [name for name, t in tensors.items()
           if isinstance(t, torch.Tensor) and t.is_floating_point() and not bool(torch.isfinite(t).all())]
    if bad:
        raise CheckpointError(f"refusing to load {path}: {what} hold non-finite values (NaN or inf) in "
                              f"{len(bad)} tensor(s), e.g. {bad[:3]}")


# ============================================================================ policy checkpoints
def load_policy_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a policy checkpoint (:func:`load_tensors`); refuse anything else, and non-finite weights."""
    path = Path(path)
    payload = load_tensors(path, map_location)
    if not isinstance(payload, dict) or payload.get("format") != POLICY_FORMAT:
        raise CheckpointError(f"refusing to load {path}: not a prism-rl policy checkpoint "
                              f"(expected format {POLICY_FORMAT!r})")
    if payload.get("version") != POLICY_VERSION:
        raise CheckpointError(f"refusing to load {path}: checkpoint version {payload.get('version')!r}, "
                              f"this code reads version {POLICY_VERSION}")
    for name in POLICY_ENTRIES:
        if name not in payload:
            raise CheckpointError(f"refusing to load {path}: entry {name!r} missing")
    if not isinstance(payload["model"], Mapping) or not isinstance(payload["signature"], Mapping):
        raise CheckpointError(f"refusing to load {path}: entries 'model' and 'signature' must be mappings")
    check_finite(payload["model"], path, "the policy weights")
    return payload


def slim_payload(payload: Mapping[str, Any]) -> dict[str, Any]:
    """A loaded checkpoint without its training-only state (optimiser, scheduler, RNGs, episode
    window): what evaluation reads (with the ``evaluation`` record when the checkpoint has one), about a
    third of the size; :func:`load_policy_checkpoint` accepts it."""
    return {k: payload[k] for k in ("format", "version", *POLICY_ENTRIES, *EVALUATION_ENTRY) if k in payload}


def check_signature(saved: Mapping[str, Any], current: Mapping[str, Any], path: Path) -> None:
    """Refuse a checkpoint written by another policy variant / encoder size / network config."""
    for name, what in (("variant", "policy variant"), ("style_dim", "encoder style size D"),
                       ("encoder", "encoder"), ("action_head", "action head")):
        if saved.get(name) != current.get(name):
            raise CheckpointError(
                f"refusing to load {path}: it was written with {what} {saved.get(name)!r}, this run uses "
                f"{current.get(name)!r}. Use the matching policy/encoder, or another run_name.")
    # a field the checkpoint predates was at its default when it was written
    defaults = {f.name: f.default for f in dataclasses.fields(HeightConfig)}
    old = {**{k: defaults.get(k) for k in current.get("config", {})}, **saved.get("config", {})}
    old = {k: list(v) if isinstance(v, tuple) else v for k, v in old.items()}
    if old != current.get("config"):
        diff = sorted(k for k in set(old) | set(current["config"]) if old.get(k) != current["config"].get(k))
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
    try:
        net = HeightActorCritic(HeightConfig.from_dict(payload["signature"]["config"]), action_spec)
        net.load_state_dict(payload["model"])
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        raise CheckpointError(f"refusing to load {path}: the weights do not fit the network it describes "
                              f"({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''})") from err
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
        raise CheckpointError(f"refusing to load {path}: not a prism-rl encoder checkpoint (format {ENCODER_FORMAT})")
    missing = [k for k in ("encoder_config", "state_dict") if not isinstance(ckpt.get(k), Mapping)]
    if missing:
        raise CheckpointError(f"refusing to load {path}: entry(ies) {missing} missing or malformed")
    check_finite(ckpt["state_dict"], Path(path), "the encoder weights")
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
    try:
        if ckpt.get("model", "prism") == "t4p":
            encoder = T4PEncoder(T4PConfig(**values))
        else:
            encoder = StandardizedEncoder(PrismEncoder(PrismEncoderConfig(**values)))
        encoder.load_state_dict(ckpt["state_dict"])
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        raise CheckpointError(f"refusing to load {path}: the weights do not fit the encoder it describes "
                              f"({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''})") from err
    encoder.eval()
    encoder.requires_grad_(False)
    return encoder
