"""Non-blocking device I/O shared by the real adapters (no pyserial, no evdev library)."""

from __future__ import annotations

import os
import stat
import tty
from pathlib import Path

from minibus.errors import ConfigError

MAX_LINE = 64 * 1024  # bytes kept without a newline before the buffer is dropped as garbage


def require(path: str | Path, what: str) -> Path:
    """``path`` as a Path, or a ConfigError naming it when nothing is there."""
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{what}: no device at {p} (check the adapter's `path` param)")
    return p


class Reader:
    """Reads whatever a tty, FIFO, character device or growing file has, without blocking.

    A regular file is followed like ``tail -f`` (and re-read from the start if it was
    truncated); a tty is put in raw mode (set its speed beforehand, e.g. ``stty -F
    /dev/ttyUSB0 9600``). After a read error the device is closed and re-opened on the
    next :meth:`read`; that re-open raises ``OSError`` while the device is missing.
    """

    def __init__(self, path: str | Path, what: str) -> None:
        self.path, self.what = Path(path), what
        self.fd: int | None = None

    def open(self) -> None:
        require(self.path, self.what)
        self._open()

    def _open(self) -> None:
        fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
        if os.isatty(fd):
            tty.setraw(fd)
        self.fd = fd

    def read(self) -> bytes:
        """Every byte available now (``b""`` if none). Raises ``OSError`` on a device error."""
        if self.fd is None:
            self._open()
        chunks = []
        try:
            st = os.fstat(self.fd)
            if stat.S_ISREG(st.st_mode) and st.st_size < os.lseek(self.fd, 0, os.SEEK_CUR):
                os.lseek(self.fd, 0, os.SEEK_SET)  # truncated: a new feed
            while True:
                try:
                    chunk = os.read(self.fd, 65536)
                except BlockingIOError:
                    break
                if not chunk:
                    break
                chunks.append(chunk)
        except OSError:
            self.close()
            raise
        return b"".join(chunks)

    def close(self) -> None:
        if self.fd is not None:
            try:
                os.close(self.fd)
            except OSError:
                pass
            self.fd = None


class LineReader(Reader):
    """A :class:`Reader` that returns complete lines (decoded, stripped, empty ones skipped)."""

    def __init__(self, path: str | Path, what: str) -> None:
        super().__init__(path, what)
        self._buf = b""
        self.overflowed = False  # set when a run of bytes without a newline was dropped

    def lines(self) -> list[str]:
        self._buf += self.read()
        *complete, self._buf = self._buf.split(b"\n")
        if len(self._buf) > MAX_LINE:
            self._buf, self.overflowed = b"", True
        out = []
        for raw in complete:
            line = raw.decode("utf-8", errors="replace").strip().strip("\x02\x03").strip()
            if line:
                out.append(line)
        return out
