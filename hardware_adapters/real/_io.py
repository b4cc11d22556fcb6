"""Non-blocking device I/O shared by the real adapters.

A serial tty is opened and configured by pyserial (:func:`open_serial`: raw mode, the
adapter's ``baudrate``, 8N1, an exclusive lock so that two processes cannot share one
port); the bytes then go through the port's non-blocking file descriptor, like those of
a FIFO, a character device or a file (tests and feeds), so every kind of path reads and
writes the same way. pyserial is imported only when a tty is opened: a robot with mock
devices needs none of it.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

from minibus.errors import ConfigError

MAX_LINE = 64 * 1024  # bytes kept without a newline before the buffer is dropped as garbage


def require(path: str | Path, what: str) -> Path:
    """``path`` as a Path, or a ConfigError naming it when nothing is there."""
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{what}: no device at {p} (check the adapter's `path` param)")
    return p


def open_serial(path: str | Path, baudrate: int, what: str) -> Any:
    """The serial port at ``path`` (a ``serial.Serial``), raw, ``baudrate`` 8N1, exclusive,
    non-blocking. Raises ``OSError`` (pyserial's ``SerialException`` is one) if it cannot
    be opened, and ConfigError if pyserial is missing."""
    try:
        import serial
    except ImportError:
        raise ConfigError(f"{what}: {path} is a serial tty, which needs pyserial (pip install pyserial)") from None
    return serial.Serial(str(path), baudrate=baudrate, timeout=0, write_timeout=0, exclusive=True)


def open_fd(path: Path, flags: int, baudrate: int, what: str) -> tuple[int, Any]:
    """``os.open(path, flags | O_NONBLOCK | O_NOCTTY)``, or for a tty its pyserial port's
    descriptor; returns ``(fd, port or None)``."""
    fd = os.open(path, flags | os.O_NONBLOCK | os.O_NOCTTY)
    if not os.isatty(fd):
        return fd, None
    os.close(fd)
    port = open_serial(path, baudrate, what)
    return port.fileno(), port


class Reader:
    """Reads whatever a tty, FIFO, character device or growing file has, without blocking.

    A regular file is followed like ``tail -f`` (and re-read from the start if it was
    truncated); a tty is opened with pyserial at ``baudrate`` (:func:`open_serial`).
    After a read error the device is closed and re-opened on the next :meth:`read`; that
    re-open raises ``OSError`` while the device is missing.
    """

    def __init__(self, path: str | Path, what: str, baudrate: int = 9600) -> None:
        self.path, self.what, self.baudrate = Path(path), what, baudrate
        self.fd: int | None = None
        self.port: Any = None  # the pyserial port of a tty

    def open(self) -> None:
        require(self.path, self.what)
        self._open()

    def _open(self) -> None:
        self.fd, self.port = open_fd(self.path, os.O_RDONLY, self.baudrate, self.what)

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
        if self.port is not None:
            try:
                self.port.close()  # closes its descriptor too
            except OSError:
                pass
            self.port, self.fd = None, None
        if self.fd is not None:
            try:
                os.close(self.fd)
            except OSError:
                pass
            self.fd = None


class LineReader(Reader):
    """A :class:`Reader` that returns complete lines (decoded, stripped, empty ones skipped)."""

    def __init__(self, path: str | Path, what: str, baudrate: int = 9600) -> None:
        super().__init__(path, what, baudrate)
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
