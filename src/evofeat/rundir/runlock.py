"""One writer per run directory: an exclusive flock on RUN/.lock while a process trains the run.

The operating system drops the lock when its holder exits, however it exits, so a crashed or
killed run never leaves a stale lock behind. The file says who holds it ("pid on host"), for the
message a second writer gets and for `evofeat status`. flock works across processes of one machine
and, on most shared filesystems (NFS v4, Lustre with flock), across machines.
"""

from __future__ import annotations

import fcntl
import os
import socket
import time
from pathlib import Path

LOCK_FILE = ".lock"
TRIES = 3  # `holder` takes a shared lock for an instant; a writer retries rather than see it as held


class RunHeld(Exception):
    """Another process holds the run; the message names it."""


class RunLock:
    """Held from `acquire` to `release` (or the process's end)."""

    def __init__(self, run_dir: str | os.PathLike[str]) -> None:
        self.path = Path(run_dir) / LOCK_FILE
        self._fd: int | None = None

    def acquire(self) -> RunLock:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        for attempt in range(TRIES):
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if attempt == TRIES - 1:
                    os.close(fd)
                    text = _lock_text(self.path)
                    by = f"another process ({text})" if text else "another process"
                    raise RunHeld(f"{self.path.parent} is being trained by {by}") from None
                time.sleep(0.05)
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)
            os.close(self._fd)  # closing the descriptor drops the flock
            self._fd = None

    def __enter__(self) -> RunLock:
        return self if self._fd is not None else self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def _lock_text(lock_path: Path) -> str:
    """What the holder wrote ('pid 123 on host'); empty while it has not written yet."""
    try:
        return lock_path.read_text().strip()
    except OSError:
        return ""


def holder(run_dir: str | os.PathLike[str]) -> str | None:
    """Who trains the run now ('pid 123 on host'), or None when nobody does."""
    path = Path(run_dir) / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return _lock_text(path) or "another process"
    finally:
        os.close(fd)  # also drops the shared lock just taken
    return None
