"""Mistakes with ``minibus view``, ``hz``, ``graph`` and ``up --metrics``: one line, exit 2.

Run in process (``minibus.cli.main.main``) where the mistake is found before anything
starts (a router is there where it is only seen once connected); no robot is needed.
"""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest
import yaml

from minibus.cli.main import main
from minibus.config.runtime import REPO_ROOT, read_yaml


def one_line_error(capsys, argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("minibus: error: ") and err.strip().count("\n") == 0, err
    return err


def argparse_error(capsys, argv: list[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err.strip().splitlines()[-1]


@pytest.fixture
def taken_port():
    with socket.socket() as s:  # a port someone else holds
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield s.getsockname()[1]


def test_view_mistakes(capsys, router, taken_port):
    assert "unknown topic 'dopamin'" in one_line_error(capsys, ["view", "--topic", "dopamin"])
    assert "a port is 0..65535" in argparse_error(capsys, ["view", "--port", "70000"])
    assert "invalid --name" in one_line_error(capsys, ["view", "--name", "a/b"])
    err = one_line_error(capsys, ["view", "--connect", router.endpoint, "--port", str(taken_port)])
    assert f"cannot serve Foxglove on 127.0.0.1:{taken_port}" in err and "in use" in err


def test_hz_and_graph_mistakes(capsys):
    assert "not a valid key expression" in one_line_error(capsys, ["hz", "dopamine//eat"])
    assert "unknown sensor 'nose'" in one_line_error(capsys, ["hz", "sensor/nose"])
    assert "--window must be at least 2" in one_line_error(capsys, ["hz", "decision", "--window", "1"])
    assert "--count must be at least 1" in one_line_error(capsys, ["hz", "decision", "--count", "0"])
    assert "no Zenoh router reachable" in one_line_error(capsys, ["graph", "--connect", "tcp/127.0.0.1:1"])


@pytest.mark.slow
def test_metrics_mistakes(capsys, tmp_path, taken_port):
    raw = read_yaml(REPO_ROOT / "config" / "robot.yaml")
    cfg = tmp_path / "robot.yaml"
    cfg.write_text(yaml.safe_dump(raw))
    assert "a port is 0..65535" in argparse_error(capsys, ["up", "--sim", "--steps", "5", "--metrics", "99999"])
    # in a subprocess: `up` configures this process's logging once it has parsed its config
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "minibus.cli.main",
            "up",
            "--config",
            str(cfg),
            "--sim",
            "--steps",
            "5",
            "--metrics",
            str(taken_port),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO_ROOT,
    )
    assert res.returncode == 2 and res.stderr.strip().count("\n") == 0, res.stderr
    assert f"cannot serve metrics on 127.0.0.1:{taken_port}" in res.stderr
    raw["metrics"] = {"enabled": True, "port": "many"}
    cfg.write_text(yaml.safe_dump(raw))
    assert "metrics.port" in one_line_error(capsys, ["up", "--config", str(cfg), "--sim", "--steps", "5"])
    raw["metrics"] = {"enabled": True, "prot": 1}
    cfg.write_text(yaml.safe_dump(raw))
    assert "metrics.prot" in one_line_error(capsys, ["up", "--config", str(cfg), "--sim", "--steps", "5"])
