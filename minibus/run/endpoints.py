"""Where a robot's embedded router listens, and how the tools find it.

``minibus up --sim`` listens on a port the OS picks on 127.0.0.1 (:func:`free_endpoint`)
unless ``--endpoint`` names one, since a fixed port fails as soon as something else holds
it (a second robot, a ROS 2 ``rmw_zenohd`` on Zenoh's 7447); real time keeps the
configured ``bus.endpoint``. While it runs, ``minibus up`` writes a *run file*
(:class:`RunFile`) with that endpoint for its config file; a tool given the same
``--config`` and no ``--connect`` connects there (:func:`running_endpoint`).

Run files live in ``$MINIBUS_RUN_DIR``, else ``$XDG_RUNTIME_DIR/minibus``, else
``<tmp>/minibus-<uid>``, one per config (by its absolute path); one whose process is gone
is ignored.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import stat
import tempfile
from pathlib import Path


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port the OS chose as free a moment ago (bind port 0, read it, release it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def free_endpoint(like: str) -> str:
    """``like`` (``proto/host:port``) with its address replaced by a free port on 127.0.0.1,
    its protocol kept (``tcp/``, or ``tls/`` on a secured bus)."""
    proto = like.split("/", 1)[0] if "/" in like else "tcp"
    return f"{proto}/127.0.0.1:{free_port()}"


MAX_RUN_FILE = 4096  # bytes: a run file is one short JSON line
_PID_MAX = 2**22  # Linux's largest pid (pid_max is at most 4194304)


def run_dir() -> Path:
    if os.environ.get("MINIBUS_RUN_DIR"):
        return Path(os.environ["MINIBUS_RUN_DIR"])
    if os.environ.get("XDG_RUNTIME_DIR"):
        return Path(os.environ["XDG_RUNTIME_DIR"]) / "minibus"
    return Path(tempfile.gettempdir()) / f"minibus-{os.getuid()}"


def _private(directory: Path) -> bool:
    """Whether ``directory`` is a real directory (not a link) of this user that nobody else
    may write to: a shared temporary directory can be made beforehand by someone else, to
    point the tools at their router or to make ``minibus up`` write through a link."""
    try:
        st = os.lstat(directory)
    except OSError:
        return False
    return stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid() and not st.st_mode & 0o022


def _path(config: str | Path) -> Path:
    digest = hashlib.sha256(str(Path(config).resolve()).encode()).hexdigest()[:16]
    return run_dir() / f"{digest}.json"


def _alive(pid: int) -> bool:
    if not 0 < pid <= _PID_MAX:  # 0 and -1 would signal a process group, not a process
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _started(pid: int) -> int | None:
    """When process ``pid`` started (clock ticks after boot, ``/proc/PID/stat`` field 22),
    or None where ``/proc`` cannot say: with the pid it names one process for good, so a
    pid reused by another process is not taken for the ``minibus up`` that wrote the file."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            text = f.read(4096)
        return int(text[text.rindex(b")") + 2 :].split()[19])  # after "pid (comm) ": field 3 on
    except (OSError, ValueError, IndexError):
        return None


def _read(path: Path) -> dict | None:
    """The run file at ``path``, or None: only a regular file of this user, not a link, a
    FIFO or a device, and at most MAX_RUN_FILE bytes, is read."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid() or st.st_size > MAX_RUN_FILE:
            return None
        entry = json.loads(os.read(fd, MAX_RUN_FILE + 1))
    except (OSError, ValueError):
        return None
    finally:
        os.close(fd)
    return entry if isinstance(entry, dict) else None


class RunFile:
    """The run file of one ``minibus up``: written by :meth:`write`, removed by
    :meth:`remove` (only if it is still this process's: a later run of the same config
    may have replaced it)."""

    def __init__(self, config: str | Path) -> None:
        self.config = Path(config).resolve()
        self.path = _path(config)

    def write(self, endpoint: str, robot_id: str) -> RunFile:
        try:
            self.path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
            if not _private(self.path.parent):  # someone else's directory: write nothing there
                return self
            tmp = self.path.with_suffix(f".{os.getpid()}.tmp")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
            with os.fdopen(fd, "w") as out:
                out.write(
                    json.dumps(
                        {
                            "pid": os.getpid(),
                            "started": _started(os.getpid()),
                            "endpoint": endpoint,
                            "robot_id": robot_id,
                            "config": str(self.config),
                        }
                    )
                    + "\n"
                )
            os.replace(tmp, self.path)
        except OSError:  # no writable run directory: the tools need --connect, as the first line says
            pass
        return self

    def remove(self) -> None:
        entry = _read(self.path)
        if entry is not None and entry.get("pid") == os.getpid():
            with contextlib.suppress(OSError):
                self.path.unlink()


def running_endpoint(config: str | Path) -> str | None:
    """The endpoint a running ``minibus up`` of ``config`` listens on, if one runs (its run
    file is ignored unless it is this user's, in a directory only this user may write to)."""
    path = _path(config)
    if not _private(path.parent):
        return None
    entry = _read(path)
    try:
        pid, endpoint = int(entry["pid"]), entry["endpoint"]
    except (ValueError, KeyError, TypeError, OverflowError):
        return None
    if not isinstance(endpoint, str) or len(endpoint) > 256 or not endpoint.isprintable():
        return None
    if not _alive(pid):
        return None
    started = entry.get("started")  # the pid may since have been given to another process
    if isinstance(started, int) and _started(pid) not in (None, started):
        return None
    return endpoint


def run_file_of(config: str | Path) -> Path:
    """Where the run file of ``config`` is (for messages)."""
    return _path(config)
