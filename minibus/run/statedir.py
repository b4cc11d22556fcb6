"""One robot per state directory: an advisory lock held for the whole run.

Two robots that checkpoint into the same directory overwrite each other's learning.
``minibus up`` takes :class:`StateLock` on ``<state>/.lock`` (``fcntl.flock``, released by
the kernel when the process ends, even on ``kill -9``: no stale lock) before anything
starts; a second ``minibus up`` on the same directory stops with one line naming the
holder.
"""

from __future__ import annotations

import fcntl
import os
import socket
from pathlib import Path

from minibus.errors import UserError


class StateLock:
    def __init__(self, directory: str | Path) -> None:
        self.path = Path(directory) / ".lock"
        self._fd: int | None = None

    def acquire(self, what: str = "") -> StateLock:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise UserError(
                f"state directory {self.path.parent} is in use by another robot ({holder}); "
                "stop it first, or pass --state with another directory"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}{', ' + what if what else ''}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
