"""Atomic file writes: a temp file beside the target, fsync, then ``os.replace``.

A reader never sees a torn file, and a crash mid-write leaves the previous version intact. Every
checkpoint, dataset file, table and record of prism-rl is written through these functions.
"""

from __future__ import annotations

import errno
import hashlib
import io
import json
import logging
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_write_json", "atomic_torch_save", "file_sha256",
           "content_sha256", "DiskWriteError", "read_jsonl", "remove_stale_temps", "TEMP_PATTERN"]

log = logging.getLogger(__name__)

#: the temporary files of :func:`atomic_write_bytes` (``.<name>.tmp-<pid>``): what a kill mid-write leaves
TEMP_PATTERN = re.compile(r"^\..+\.tmp-\d+$")
#: errors of a full disk, a quota or a file-size limit (``ulimit -f``)
_NO_ROOM = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT}


class DiskWriteError(OSError):
    """A write refused by the machine (disk full, quota, file-size limit): the message names the file
    and says that its previous version is kept."""

    def __str__(self) -> str:
        return str(self.strerror)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (parent folders are created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as err:
        if err.errno in _NO_ROOM:
            kept = "its previous version is kept" if path.exists() else "nothing was written there"
            raise DiskWriteError(err.errno, f"cannot write {path} ({len(data)} bytes): {os.strerror(err.errno)} "
                                 f"({kept}); free some space or raise the limit, then run again") from err
        raise
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """``atomic_write_bytes`` of UTF-8 text."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any, **kwargs) -> Path:
    """JSON (indented, sorted keys unless overridden by ``kwargs``) written atomically."""
    kwargs = {"indent": 2, "sort_keys": True, **kwargs}
    return atomic_write_text(path, json.dumps(obj, **kwargs) + "\n")


def atomic_torch_save(path: str | os.PathLike, obj: Any) -> Path:
    """``torch.save`` to ``path`` atomically (load it back with ``torch.load(..., weights_only=True)``)."""
    import torch

    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return atomic_write_bytes(path, buffer.getvalue())


def file_sha256(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes (read in ``chunk``-byte pieces)."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(chunk), b""):
            digest.update(block)
    return digest.hexdigest()


def content_sha256(obj: Any) -> str:
    """Hex sha256 of a nested payload's *content*: mappings in sorted key order, lists and tuples in
    order, tensors (and numpy arrays) by dtype, shape and bytes, other leaves by ``repr``.

    The same content gives the same digest however it was serialised (``torch.save`` round trips,
    memory-mapped copies), so it is stored inside checkpoints and dataset metadata and checked on load.
    """
    digest = hashlib.sha256()
    _feed(digest, obj)
    return digest.hexdigest()


def _feed(digest, obj: Any) -> None:
    if isinstance(obj, Mapping):
        digest.update(b"{")
        for key in sorted(obj, key=repr):
            digest.update(repr(key).encode() + b":")
            _feed(digest, obj[key])
        digest.update(b"}")
    elif isinstance(obj, (list, tuple)):
        digest.update(b"[")
        for item in obj:
            _feed(digest, item)
            digest.update(b",")
        digest.update(b"]")
    elif hasattr(obj, "detach") and hasattr(obj, "dtype"):  # a torch tensor
        import torch

        t = obj.detach().cpu()
        digest.update(f"tensor:{t.dtype}:{tuple(t.shape)}:".encode())
        # a fresh dense copy: any strides (a corrupted file can give a one-element tensor stride 254,
        # which .contiguous() keeps) hash as the values in row-major order
        flat = torch.empty(t.numel(), dtype=t.dtype).copy_(t.reshape(-1))
        digest.update(flat.view(torch.uint8).numpy().tobytes())
    elif hasattr(obj, "tobytes") and hasattr(obj, "dtype"):  # a numpy array
        import numpy as np

        a = np.ascontiguousarray(obj)
        digest.update(f"array:{a.dtype}:{a.shape}:".encode() + a.tobytes())
    else:
        digest.update(f"{type(obj).__name__}:{obj!r}".encode())


def read_jsonl(path: str | os.PathLike, *, warn: bool = True) -> list[Any]:
    """The records of a JSON-lines file (``metrics.jsonl``, ``eval.jsonl``), blank lines skipped.

    A last line that does not parse (what a kill during an append leaves) is dropped, with a warning
    on stderr naming the file and line; a bad line before the last is an error.

    Raises:
        ValueError: ``path``, the line number and why, for a bad line that is not the last.
    """
    path = Path(path)
    lines = path.read_text(encoding="utf-8", errors="replace").split("\n")
    numbered = [(i + 1, line) for i, line in enumerate(lines) if line.strip()]
    rows = []
    for k, (number, line) in enumerate(numbered):
        try:
            rows.append(json.loads(line))
        except ValueError as err:
            if k == len(numbered) - 1:
                if warn:
                    log.warning("warning: %s:%d: dropped a torn last line (%d characters that are not a JSON "
                                "record: %s; a process was killed while appending it)", path, number, len(line), err.msg)
                break
            raise ValueError(f"{path}:{number}: not a JSON record ({err.msg}); only a torn last line is "
                             "dropped, this one is followed by others") from None
    return rows


def remove_stale_temps(folder: str | os.PathLike) -> list[Path]:
    """Remove the temporary files of interrupted atomic writes (:data:`TEMP_PATTERN`) directly in
    ``folder``; returns them. Only for a folder whose writer holds its lock (:mod:`prism_rl.runlock`):
    no other process is writing there."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = []
    for path in sorted(folder.iterdir()):
        if TEMP_PATTERN.match(path.name) and path.is_file():
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed
