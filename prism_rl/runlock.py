"""One process per run directory: a lock file taken with ``fcntl.flock``.

``prism-train`` holds the lock of its run directory and ``prism-eval`` the lock of its job directory
for as long as they write there, so a second process on the same directory (a second ``prism-train``
of the same ``run_name``, a ``resume=auto`` of a run that is still training) is refused before it
writes anything, naming the process that holds the directory.

The lock is ``<dir>/.lock``: an exclusive ``flock`` on it, with the holder's pid, host, command and
start time written inside (for the message only). The kernel releases a ``flock`` when its process
ends, however it ends, so the lock of a killed process is free at once: the next process takes it
over (and says so); no pid is guessed. A process that ends normally removes the file.

``flock`` is advisory and local: it does not stop a process that does not take the lock, and on a
network file system without lock support the pid recorded in the file is checked instead (a live
process on this host holds the directory; one on another host is trusted to hold it).
"""

from __future__ import annotations

import errno
import json
import logging
import os
import socket
import time
from pathlib import Path
from typing import Any

__all__ = ["LOCK_NAME", "RunDirLocked", "RunLock", "lock_holder", "check_unlocked"]

log = logging.getLogger(__name__)

LOCK_NAME = ".lock"

#: resolved directory -> the RunLock this process holds on it (its own checks do not refuse it)
_HELD: dict[str, "RunLock"] = {}


class RunDirLocked(FileExistsError):
    """The directory is in use by another live process (the message names it)."""


def _key(folder: str | os.PathLike) -> str:
    return str(Path(folder).absolute().resolve())


def _read_info(fd: int) -> dict[str, Any]:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        data = os.read(fd, 4096)
        info = json.loads(data.decode("utf-8")) if data.strip() else {}
        return info if isinstance(info, dict) else {}
    except (OSError, ValueError):
        return {}


def _pid_alive(pid: Any) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _no_flock(err: OSError) -> bool:
    return err.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL)


def _describe(folder: Path, info: dict[str, Any]) -> str:
    who = [f"pid {info['pid']}"] if "pid" in info else []
    who += [f"on {info['host']}"] if info.get("host") else []
    who = " ".join(who)
    who += (", " if who else "") + f"since {info['started']}" if info.get("started") else ""
    return f"{folder} is in use by {info.get('command') or 'another process'}" + (f" ({who})" if who else "")


def lock_holder(folder: str | os.PathLike) -> dict[str, Any] | None:
    """What holds ``folder``'s lock (the holder's pid / host / command / start, possibly ``{}``), or
    ``None`` when it is free: no lock file, one left by a process that has ended, or one this process
    holds. Reads only; creates nothing."""
    folder = Path(folder)
    if folder.exists() and _key(folder) in _HELD:
        return None
    path = folder / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDONLY)
    except (FileNotFoundError, NotADirectoryError):
        return None
    try:
        import fcntl

        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return _read_info(fd)
        except OSError as err:
            if not _no_flock(err):
                raise
            info = _read_info(fd)  # no flock here: trust a live pid on this host
            if info.get("host") not in (None, socket.gethostname()) or _pid_alive(info.get("pid")):
                return info
            return None
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def check_unlocked(folder: str | os.PathLike, what: str = "choose another directory") -> None:
    """Raise :class:`RunDirLocked` when another live process holds ``folder`` (``what``: how to go on)."""
    info = lock_holder(folder)
    if info is not None:
        raise RunDirLocked(f"{_describe(Path(folder), info)}: wait for it to end (or stop it), or {what}")


class RunLock:
    """The lock of one directory, for one process (``with RunLock(dir, "prism-train"):``).

    :meth:`acquire` creates the directory if needed, takes the lock or raises :class:`RunDirLocked`,
    and records in :attr:`took_over` what a killed holder had written (``None`` when the lock was
    not left behind). :meth:`release` removes the lock file; a killed process leaves it, free.
    """

    def __init__(self, folder: str | os.PathLike, command: str, what: str = "choose another directory"):
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.command = command
        self.what = what
        self.took_over: dict[str, Any] | None = None
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> "RunLock":
        import fcntl

        if self._fd is not None:
            return self
        key = _key(self.folder) if self.folder.exists() else None
        if key is not None and key in _HELD:
            raise RunDirLocked(f"{self.folder} is already in use by this process ({_HELD[key].command}): "
                               f"{self.what}")
        self.folder.mkdir(parents=True, exist_ok=True)
        for _ in range(100):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                info = _read_info(fd)
                os.close(fd)
                raise RunDirLocked(f"{_describe(self.folder, info)}: wait for it to end (or stop it), or {self.what}")
            except OSError as err:
                if not _no_flock(err):
                    os.close(fd)
                    raise
                info = _read_info(fd)
                if info.get("pid") != os.getpid() and (
                        info.get("host") not in (None, socket.gethostname()) or _pid_alive(info.get("pid"))):
                    os.close(fd)
                    raise RunDirLocked(f"{_describe(self.folder, info)}: wait for it to end (or stop it), "
                                       f"or {self.what}")
            # the file may have been removed (and another one made) between open and flock: retry then
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            previous = _read_info(fd)
            if previous and previous.get("pid") != os.getpid():
                self.took_over = previous
            info = {"pid": os.getpid(), "host": socket.gethostname(), "command": self.command,
                    "started": time.strftime("%Y-%m-%d %H:%M:%S %Z")}
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            os.write(fd, (json.dumps(info) + "\n").encode("utf-8"))
            self._fd = fd
            _HELD[_key(self.folder)] = self
            if self.took_over is not None:
                pid = self.took_over.get("pid", "?")
                log.warning("[%s] %s: took over the lock left by process %s (%s), which is no longer running",
                            self.command, self.folder, pid, self.took_over.get("command", "unknown command"))
            return self
        raise RunDirLocked(f"{self.folder}: could not take {self.path} (it kept being replaced): {self.what}")

    def release(self) -> None:
        """Remove the lock file and release the lock (nothing when not held)."""
        if self._fd is None:
            return
        _HELD.pop(_key(self.folder), None)
        try:
            self.path.unlink(missing_ok=True)
        except OSError:
            pass
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> "RunLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self):  # pragma: no cover - a lock object dropped without release
        try:
            if self._fd is not None:
                os.close(self._fd)
        except Exception:
            pass
