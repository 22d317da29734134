"""One writer per run folder: an exclusive ``flock`` on ``<run>/run.lock``.

The lock belongs to the open file, so the kernel drops it when the holder exits in any way
(``kill -9`` included): a stale lock never blocks a later ``resume``.  The file keeps the holder's
pid (for the error message and for ``show``, which says "interrupted" once nobody holds the lock).
Evaluation workers are started with ``spawn``, so they do not inherit the descriptor.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path

LOCK_FILENAME = "run.lock"


class RunLocked(ValueError):
    """Another process is writing this run folder."""


def _read_pid(fd: int) -> int | None:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 64).decode("ascii", errors="replace").strip()
        return int(text) if text.isdigit() else None
    except OSError:
        return None


class RunLock:
    """Exclusive, non-blocking lock of one run folder; :meth:`acquire` raises :class:`RunLocked` if held."""

    def __init__(self, run_dir: str | Path):
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_FILENAME
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> RunLock:
        if self._fd is not None:
            return self
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _read_pid(fd)
            os.close(fd)
            who = f"process {pid}" if pid else "another process"
            raise RunLocked(
                f"{self.run_dir} is being written by {who} (a run or resume holds {self.path}); "
                "wait for it to finish or stop it, then resume"
            ) from None
        except BaseException:
            os.close(fd)
            raise
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        with contextlib.suppress(OSError):  # a read-only remount under our feet
            os.ftruncate(fd, 0)
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def lock_holder(run_dir: str | Path) -> int | None:
    """The pid holding ``run_dir``'s lock (0 when held but unnamed), or None when nobody holds it.

    Works on read-only folders (``flock`` needs no write access); a folder without a lock file has
    no holder.
    """
    path = Path(run_dir) / LOCK_FILENAME
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _read_pid(fd) or 0
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)
