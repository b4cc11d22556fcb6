"""Fixtures for system tests: ``minibus`` subprocesses on a free loopback port.

Every process a test starts runs in its own session (process group) and is killed with
its group at teardown, so a failing test never leaves a supervisor or child behind. Its
working directory is the test's ``tmp_path``: what a command writes to a relative path
(``state/<robot>/`` of ``minibus up`` without ``--state``) stays out of the checkout.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from minibus.testing import free_port, poll_until

REPO = Path(__file__).resolve().parents[2]


class Cli:
    """Runs ``minibus`` commands against one robot config on one endpoint."""

    def __init__(self, tmp_path: Path, config: dict) -> None:
        self.tmp_path = tmp_path
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        config = {**config, "bus": {**config.get("bus", {}), "mode": "embedded", "endpoint": self.endpoint}}
        self.config_path = tmp_path / "robot.yaml"
        self.config_path.write_text(yaml.safe_dump(config))
        self.procs: list[subprocess.Popen] = []
        self.env = {**os.environ, "MINIBUS_LOG_LEVEL": os.environ.get("MINIBUS_LOG_LEVEL", "info")}

    def argv(self, *args: str) -> list[str]:
        return [sys.executable, "-m", "minibus.cli.main", *args]

    def run(self, *args: str, timeout: float = 30, config: bool = True) -> subprocess.CompletedProcess:
        extra = ["--config", str(self.config_path)] if config else []
        return subprocess.run(
            self.argv(*args, *extra), capture_output=True, text=True, timeout=timeout, cwd=self.tmp_path, env=self.env
        )

    def start(self, *args: str) -> subprocess.Popen:
        """Start ``minibus ARGS`` in the background; its output goes to files, never to a
        pipe nobody reads (a chatty supervisor would block on a full pipe)."""
        n = len(self.procs)
        out, err = self.tmp_path / f"proc{n}.out", self.tmp_path / f"proc{n}.err"
        with open(out, "w") as fo, open(err, "w") as fe:
            proc = subprocess.Popen(
                self.argv(*args, "--config", str(self.config_path)),
                cwd=self.tmp_path,
                env=self.env,
                stdout=fo,
                stderr=fe,
                text=True,
                start_new_session=True,
            )
        proc.out_path, proc.err_path = out, err
        self.procs.append(proc)
        return proc

    @staticmethod
    def finish(proc: subprocess.Popen, timeout: float = 20) -> tuple[str, str]:
        """Wait for ``proc`` (bounded) and return its stdout and stderr."""
        proc.wait(timeout=timeout)
        return proc.out_path.read_text(), proc.err_path.read_text()

    def up(self, *args: str) -> subprocess.Popen:
        proc = self.start("up", *args)
        self.wait_for(lambda: proc.poll() is not None or len(self.services()) > 0, 20, "supervisor up")
        return proc

    def services(self) -> dict[str, dict]:
        res = self.run("list", "--json", "--timeout", "0.5")
        if res.returncode != 0:
            return {}
        rows = [json.loads(line) for line in res.stdout.splitlines() if line.strip()]
        return {r["service"]: r for r in rows}

    @staticmethod
    def wait_for(pred, timeout: float, what: str, interval: float = 0.2):
        return poll_until(pred, timeout, what, interval=interval)

    def close(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            try:
                proc.wait(timeout=10)
            except Exception:  # noqa: BLE001
                pass


@pytest.fixture
def cli_factory(tmp_path):
    made: list[Cli] = []

    def make(config: dict) -> Cli:
        cli = Cli(tmp_path, config)
        made.append(cli)
        return cli

    yield make
    for cli in made:
        cli.close()


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead for our purposes
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False
