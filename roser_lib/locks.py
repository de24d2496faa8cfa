"""One writer per folder: an exclusive lock file ``<folder>/.lock``.

``with RunLock(folder): ...`` creates ``folder/.lock`` with ``O_CREAT | O_EXCL`` (atomic on local
file systems and on NFSv3+), holding JSON ``{"pid", "host", "started"}``, and removes it on exit.
A second process that tries to take the lock gets :class:`LockedError` naming the file and its
holder. A lock left by a dead process on this host (the pid no longer exists) is reported with a
warning and taken over. A lock from another host cannot be checked from here, so it is treated as
held: remove the file by hand once that job is known to be dead (``scancel``, a crashed node).

The study runner locks each cell folder; the trainer locks each run folder.
"""
from __future__ import annotations

import json
import os
import socket
import time
import warnings
from pathlib import Path

LOCK_NAME = ".lock"


class LockedError(RuntimeError):
    """The folder is locked by another live process (or by a process on another host)."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by another user
        return True
    return True


def read_lock(path: str | Path) -> dict | None:
    """The holder recorded in a lock file, ``{}`` for an unreadable one, None when there is none."""
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError):  # half-written by a process that died between create and write
        return {}


class RunLock:
    """Context manager holding ``folder/.lock`` for the lifetime of the ``with`` block."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.held = False

    def _create(self) -> bool:
        try:
            fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            return False
        holder = {"pid": os.getpid(), "host": socket.gethostname(),
                  "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        with os.fdopen(fd, "w") as f:
            json.dump(holder, f)
            f.flush()
            os.fsync(f.fileno())
        return True

    def acquire(self) -> "RunLock":
        self.folder.mkdir(parents=True, exist_ok=True)
        for _ in range(3):  # a stale lock removed by us may be re-taken by a racing process
            if self._create():
                self.held = True
                return self
            holder = read_lock(self.path)
            if holder is None:  # released between our attempt and the read
                continue
            pid, host = holder.get("pid"), holder.get("host")
            if host == socket.gethostname() and isinstance(pid, int) and not _pid_alive(pid):
                warnings.warn(f"{self.path}: stale lock of dead process {pid} on {host} "
                              f"(started {holder.get('started', '?')}); taking it over", stacklevel=2)
                self.path.unlink(missing_ok=True)
                continue
            if not holder:  # unreadable: maybe being written right now; never steal it
                raise LockedError(f"{self.path} exists but is unreadable; if no process uses {self.folder}, "
                                  f"delete the file")
            where = "this host" if host == socket.gethostname() else f"host {host}"
            hint = (f"wait for it or stop it (kill {pid})" if host == socket.gethostname() else
                    "if that job is dead (cancelled, node crashed), delete the lock file")
            raise LockedError(f"{self.folder} is locked by process {pid} on {where} since "
                              f"{holder.get('started', '?')} ({self.path}); {hint}")
        raise LockedError(f"{self.path}: could not take the lock (another process keeps re-creating it)")

    def release(self) -> None:
        if self.held:
            self.path.unlink(missing_ok=True)
            self.held = False

    def __enter__(self) -> "RunLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
