"""Helpers for the tests of examples/: the configs they run with, and ``minibus`` run the
way a user runs it, from a working directory that is a temporary one (``PYTHONPATH``
makes ``examples`` importable there, as the repository root does for a user)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from minibus.config.runtime import REPO_ROOT, read_yaml
from minibus.testing import free_port, poll_until

EXAMPLES = REPO_ROOT / "examples"


def with_mood() -> dict[str, Any]:
    """config/robot.yaml with examples/mood/entry.yaml's service added, as the guide says."""
    robot = read_yaml(REPO_ROOT / "config" / "robot.yaml")
    entry = read_yaml(EXAMPLES / "mood" / "entry.yaml")
    return {**robot, "services": [*robot["services"], *entry["services"]]}


class Minibus:
    """``minibus`` commands run in ``cwd`` on a free loopback endpoint; ``close`` kills
    every background one with its process group."""

    def __init__(self, cwd: Path) -> None:
        self.cwd = cwd
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join(p for p in (str(REPO_ROOT), os.environ.get("PYTHONPATH", "")) if p),
        }
        self.procs: list[subprocess.Popen] = []

    def config(self, raw: dict[str, Any], name: str = "robot.yaml") -> Path:
        """Write ``raw`` into ``cwd`` with this endpoint (a free port, never the router's default)."""
        path = self.cwd / name
        path.write_text(yaml.safe_dump({**raw, "bus": {**raw.get("bus", {}), "endpoint": self.endpoint}}))
        return path

    def run(self, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "minibus.cli.main", *args],
            capture_output=True,
            text=True,
            timeout=timeout,
            cwd=self.cwd,
            env=self.env,
        )

    def start(self, *args: str) -> subprocess.Popen:
        n = len(self.procs)
        with open(self.cwd / f"proc{n}.out", "w") as out, open(self.cwd / f"proc{n}.err", "w") as err:
            proc = subprocess.Popen(
                [sys.executable, "-m", "minibus.cli.main", *args],
                cwd=self.cwd,
                env=self.env,
                stdout=out,
                stderr=err,
                text=True,
                start_new_session=True,
            )
        self.procs.append(proc)
        return proc

    def up(self, *args: str, timeout: float = 60) -> subprocess.Popen:
        """``minibus up ARGS`` in the background, once its services answer ``minibus list``."""
        proc = self.start("up", *args)
        config = args[args.index("--config") + 1] if "--config" in args else None

        def listed() -> bool:
            if proc.poll() is not None:
                raise AssertionError(f"minibus up exited {proc.returncode}")
            res = self.run("list", "--json", "--timeout", "0.5", *(["--config", config] if config else []))
            return res.returncode == 0 and bool(res.stdout.strip())

        poll_until(listed, timeout, "minibus up's services listed", interval=0.3)
        return proc

    def close(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                    proc.wait(timeout=20)
                except (ProcessLookupError, subprocess.TimeoutExpired):
                    try:
                        os.killpg(proc.pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                    proc.wait(timeout=10)


@pytest.fixture
def minibus(tmp_path):
    m = Minibus(tmp_path)
    yield m
    m.close()
