"""Where a robot's embedded router listens: a free port for a simulation, and how the
tools find it.

A lock-stepped simulation (``minibus up --sim``) needs no fixed port, and a fixed one
fails as soon as something else holds it (a second robot, a ROS 2 ``rmw_zenohd``, which
defaults to Zenoh's 7447 as well). So ``--sim`` listens on a port the OS picks on
127.0.0.1 (:func:`free_endpoint`) unless ``--endpoint`` names one; real time keeps the
configured ``bus.endpoint`` (other machines and tools are configured with it).

While it runs, ``minibus up`` writes a *run file* (:class:`RunFile`): the endpoint it
listens on, for its config file. A tool given the same ``--config`` and no ``--connect``
(``minibus echo``, ``list``, ``pub``, ...) connects there (:func:`running_endpoint`); the
first line ``minibus up`` prints names the endpoint too, for ``--connect``. Run files
live in ``$MINIBUS_RUN_DIR``, else ``$XDG_RUNTIME_DIR/minibus``, else
``<tmp>/minibus-<uid>``, one per config (by its absolute path); one whose process is gone
is ignored.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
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


def run_dir() -> Path:
    if os.environ.get("MINIBUS_RUN_DIR"):
        return Path(os.environ["MINIBUS_RUN_DIR"])
    if os.environ.get("XDG_RUNTIME_DIR"):
        return Path(os.environ["XDG_RUNTIME_DIR"]) / "minibus"
    return Path(tempfile.gettempdir()) / f"minibus-{os.getuid()}"


def _path(config: str | Path) -> Path:
    digest = hashlib.sha256(str(Path(config).resolve()).encode()).hexdigest()[:16]
    return run_dir() / f"{digest}.json"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class RunFile:
    """The run file of one ``minibus up``: written by :meth:`write`, removed by
    :meth:`remove` (only if it is still this process's: a later run of the same config
    may have replaced it)."""

    def __init__(self, config: str | Path) -> None:
        self.config = Path(config).resolve()
        self.path = _path(config)

    def write(self, endpoint: str, robot_id: str) -> "RunFile":
        try:
            self.path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
            tmp = self.path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps({"pid": os.getpid(), "endpoint": endpoint, "robot_id": robot_id,
                                       "config": str(self.config)}) + "\n")
            os.replace(tmp, self.path)
        except OSError:  # no writable run directory: the tools need --connect, as the first line says
            pass
        return self

    def remove(self) -> None:
        try:
            if json.loads(self.path.read_text()).get("pid") == os.getpid():
                self.path.unlink()
        except (OSError, ValueError):
            pass


def running_endpoint(config: str | Path) -> str | None:
    """The endpoint a running ``minibus up`` of ``config`` listens on, if one runs."""
    try:
        entry = json.loads(_path(config).read_text())
        pid, endpoint = int(entry["pid"]), str(entry["endpoint"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return endpoint if _alive(pid) else None
