"""A ``prism-train`` run directory's bookkeeping, beside the algorithm (:mod:`prism_rl.train.ppo`).

Run directory ``<run_dir>``: ``config.json`` (the resolved config), ``checkpoints/last.pt`` and
``final.pt``, ``metrics.jsonl`` (one line per update), ``eval.jsonl`` (periodic evaluation) and the
logger's folder (:data:`RUN_LOGS`). This module owns what happens to that directory around training:

- **what ``resume`` finds** (:func:`resume_point`, :func:`check_run_dir`): the checkpoint to continue,
  or the refusal (an existing checkpoint with ``resume=false``, none with ``resume=true``, a checkpoint
  of another config: :func:`check_resume_config`);
- **one process per directory** (:class:`RunDir` holds ``<run_dir>/.lock``, :mod:`prism_rl.runlock`);
- **clean-up at start** (:meth:`RunDir.clean`: temporary files of interrupted atomic writes; the logs
  of a run killed before its first checkpoint when it starts afresh) and **log trimming on resume**
  (:meth:`RunDir.trim_logs`: lines written after the checkpoint are dropped);
- **appends** that name the file and keep the last checkpoint when the disk is full
  (:meth:`RunDir.append`), and **removal of what a failed fresh run wrote** (:meth:`RunDir.close`);
- **the process's RNG states** in a checkpoint (:func:`rng_state`, :func:`restore_rng`).
"""

from __future__ import annotations

import json
import logging
import os
import random
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from prism_rl.hparams import flatten_hparams
from prism_rl.io import atomic_write_text, read_jsonl, remove_stale_temps
from prism_rl.runlock import RunLock, check_unlocked
from prism_rl.train.checkpoint import load_policy_checkpoint
from prism_rl.validation import ConfigError

__all__ = ["RUN_LOGS", "RESUME_KEPT", "RunDir", "check_run_dir", "resume_point", "check_resume_config",
           "rng_state", "restore_rng"]

log = logging.getLogger(__name__)

#: what a run writes besides its checkpoints (a directory holding these but no checkpoint is a run
#: that stopped before its first checkpoint)
RUN_LOGS = ("metrics.jsonl", "eval.jsonl", "tb", "csv")
#: config sections a continued run keeps: what it trains on (``seed``: its scenario stream, ``env``,
#: ``prism``) and how (``ppo``); the network is checked by the checkpoint's signature. The rest
#: (``total_frames``, ``eval``, the collector, threads, logging) may change on resume.
RESUME_KEPT = ("seed", "env", "ppo", "prism")
LOCKED_HINT = "choose another run_name"


def check_run_dir(cfg, run_dir: str | os.PathLike) -> Path | None:
    """The checkpoint ``cfg.resume`` continues from (``None``: a fresh run), or an error: the run
    directory is in use by another process (:class:`prism_rl.runlock.RunDirLocked`), or what
    :func:`resume_point` refuses."""
    check_unlocked(run_dir, LOCKED_HINT)
    return resume_point(cfg, run_dir)[0]


def resume_point(cfg, run_dir: str | os.PathLike, map_location: str | torch.device = "cpu"
                 ) -> tuple[Path | None, dict[str, Any] | None]:
    """``(checkpoint path, loaded checkpoint)`` that ``cfg.resume`` continues from, ``(None, None)`` for a
    fresh run, or an error.

    Raises:
        FileExistsError: ``resume=false`` and the run has a checkpoint; or no checkpoint but logs of
            an earlier run (they would mix with this run's; ``resume=auto`` starts such a run afresh,
            removing them: without a checkpoint there is nothing to continue).
        FileNotFoundError: ``resume=true`` and there is no checkpoint (``resume=auto`` starts fresh then).
        CheckpointError: the checkpoint does not load (:func:`load_policy_checkpoint`).
        ConfigError: ``cfg`` differs from the checkpoint's config (:func:`check_resume_config`).
    """
    run_dir = Path(run_dir)
    last = run_dir / "checkpoints" / "last.pt"
    if last.exists():
        if cfg.resume is False:
            raise FileExistsError(f"{last} exists: pass resume=true (or resume=auto) to continue that run, or "
                                  "choose another run_name")
        payload = load_policy_checkpoint(last, map_location)
        check_resume_config(cfg, payload["config"], last)
        return last, payload
    if cfg.resume is True:
        raise FileNotFoundError(f"resume=true but there is no checkpoint to continue at {last}; "
                                "resume=auto starts a fresh run when there is none")
    stale = [name for name in RUN_LOGS if (run_dir / name).exists()]
    if stale and cfg.resume is False:
        raise FileExistsError(f"{run_dir} holds {', '.join(stale)} of a run that stopped before its first checkpoint "
                              "(nothing to resume): pass resume=auto to start it afresh (they are replaced), remove "
                              "them, or choose another run_name, so the logs of two runs do not mix")
    return None, None


def check_resume_config(cfg, saved: Mapping[str, Any], path: str | os.PathLike) -> None:
    """Refuse to continue the run of checkpoint ``path`` (its config ``saved``) with other values in
    :data:`RESUME_KEPT`: a changed default (``conf/ppo/default.yaml``) or a forgotten override
    (``regime=paper``) would otherwise change a run half-way without a word.

    Raises:
        ConfigError: naming every differing field with this config's value and the checkpoint's.
    """
    now = cfg.to_dict()
    old = flatten_hparams({k: saved.get(k) for k in RESUME_KEPT if k in saved})
    new = flatten_hparams({k: now[k] for k in RESUME_KEPT if k in saved})
    # fields the checkpoint predates are not compared (it cannot say which value it used)
    changed = [f"{name}={new.get(name, '<unset>')!r} (checkpoint: {value!r})"
               for name, value in sorted(old.items()) if new.get(name, "<unset>") != value]
    if changed:
        raise ConfigError(f"resume continues {path} as it was trained, but this config differs in "
                          f"{', '.join(changed)}: pass the checkpoint's values (the run's config.json), "
                          "or choose another run_name for a new run")


# ============================================================================== RNG states
def rng_state(device: torch.device) -> dict[str, Any]:
    """The torch, numpy, python (and CUDA on a CUDA ``device``) RNG states, as checkpoint tensors."""
    np_state = np.random.get_state()
    py_state = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy": torch.from_numpy(np_state[1].astype(np.int64)),
        "numpy_pos": int(np_state[2]),
        "python_version": int(py_state[0]),
        "python": torch.tensor(py_state[1], dtype=torch.int64),
        "cuda": [t.cpu() for t in torch.cuda.get_rng_state_all()] if device.type == "cuda" else [],
    }


def restore_rng(rng: Mapping[str, Any], device: torch.device) -> None:
    """Set the process's RNGs from :func:`rng_state`'s mapping (``KeyError`` / ``ValueError`` when malformed)."""
    torch.set_rng_state(rng["torch"].cpu())
    np.random.set_state(("MT19937", rng["numpy"].cpu().numpy().astype(np.uint32), int(rng["numpy_pos"]), 0, 0.0))
    random.setstate((rng["python_version"], tuple(rng["python"].tolist()), None))
    if device.type == "cuda" and rng.get("cuda"):
        torch.cuda.set_rng_state_all([t.cpu() for t in rng["cuda"]])


# ============================================================================== the directory
class RunDir:
    """One run directory, held by this process from :meth:`acquire` to :meth:`close`.

    Args:
        path: the run directory (created on :meth:`acquire`'s first write, not before).
        command: the holder's name in the lock (``prism-train``).
    """

    def __init__(self, path: str | os.PathLike, command: str = "prism-train"):
        self.path = Path(path)
        self.ckpt_dir = self.path / "checkpoints"
        self.created = not self.path.exists()
        self.lock = RunLock(self.path, command, LOCKED_HINT)

    def acquire(self) -> "RunDir":
        """Take the directory's lock (a second process is refused, a killed one's lock is taken over)."""
        self.lock.acquire()
        return self

    def release(self, failed: bool = False) -> None:
        """Release the lock; after a failure, remove the directory if this run made it and it is empty."""
        self.lock.release()
        if failed and self.created and self.path.is_dir() and not any(self.path.iterdir()):
            self.path.rmdir()

    def clean(self, fresh: bool, resume: Any) -> None:
        """What a killed run left: temporary files of interrupted atomic writes (no other process writes
        here: this one holds the lock), and, for a fresh start, the logs of a run that stopped before
        its first checkpoint (``resume=auto``: nothing to continue, nothing lost)."""
        self.path.mkdir(parents=True, exist_ok=True)
        removed = remove_stale_temps(self.path) + remove_stale_temps(self.ckpt_dir)
        if removed:
            log.warning("removed %d temporary file(s) of interrupted writes: %s", len(removed),
                        ", ".join(p.name for p in removed))
        stale = [name for name in RUN_LOGS if (self.path / name).exists()] if fresh else []
        if stale:
            for name in stale:
                path = self.path / name
                shutil.rmtree(path) if path.is_dir() else path.unlink()
            log.warning("%s holds no checkpoint (the run stopped before its first one): starting it afresh "
                        "(resume=%s; removed %s)", self.path, resume, ", ".join(stale))

    def trim_logs(self, frames: int) -> None:
        """``metrics.jsonl`` / ``eval.jsonl``: drop the lines written after the checkpoint at ``frames``
        (a torn last line, a kill during the append, is dropped with a warning)."""
        for name in ("metrics.jsonl", "eval.jsonl"):
            path = self.path / name
            if path.exists():
                kept = [row for row in read_jsonl(path) if isinstance(row, dict) and row.get("frames", 0) <= frames]
                atomic_write_text(path, "".join(json.dumps(row) + "\n" for row in kept))

    def write_config(self, config: Mapping[str, Any]) -> None:
        atomic_write_text(self.path / "config.json", json.dumps(dict(config), indent=2, default=str))

    def append(self, name: str, record: Mapping[str, Any]) -> None:
        """One JSON line appended to ``<run_dir>/<name>``; a full disk, a quota or a file-size limit is a
        :class:`~prism_rl.io.DiskWriteError` naming the file (the last checkpoint is kept)."""
        import errno

        from prism_rl.io import DiskWriteError

        path = self.path / name
        try:
            with open(path, "a") as f:
                f.write(json.dumps(record) + "\n")
        except OSError as err:
            if err.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT):
                raise DiskWriteError(err.errno, f"cannot append to {path}: {os.strerror(err.errno)} (the last "
                                     f"checkpoint, {self.ckpt_dir / 'last.pt'}, is kept; a torn last line is dropped "
                                     "on resume); free some space or raise the limit, then resume=true") from err
            raise

    def close(self, failed: bool) -> None:
        """Release the directory; a run that failed before its first checkpoint cannot be resumed, so
        what it wrote is removed first (:meth:`remove_run_files`)."""
        if failed and not (self.ckpt_dir / "last.pt").exists():
            self.remove_run_files()
        self.release(failed)

    def remove_run_files(self) -> None:
        """Remove ``config.json`` and :data:`RUN_LOGS`, and the run directory if this run made it and it
        is empty, so a new run in the same place starts clean."""
        for name in ("config.json", *RUN_LOGS):
            path = self.path / name
            if path.is_dir():
                shutil.rmtree(path)
            elif path.exists():
                path.unlink()
        for path in (self.ckpt_dir, self.path if self.created else None):
            if path is not None and path.is_dir() and not any(path.iterdir()):
                path.rmdir()
