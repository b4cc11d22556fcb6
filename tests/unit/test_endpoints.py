"""Run files: how the tools find a ``--sim`` robot listening on a free port."""

import json
import subprocess
import sys

from minibus.endpoints import RunFile, free_endpoint, running_endpoint


def test_a_run_file_names_the_endpoint_of_its_config_while_its_process_lives(tmp_path, monkeypatch):
    monkeypatch.setenv("MINIBUS_RUN_DIR", str(tmp_path / "run"))
    config, other = tmp_path / "robot.yaml", tmp_path / "other.yaml"
    assert running_endpoint(config) is None
    run = RunFile(config).write("tcp/127.0.0.1:40001", "mini")
    assert running_endpoint(config) == "tcp/127.0.0.1:40001"
    assert running_endpoint(tmp_path / "." / "robot.yaml") == "tcp/127.0.0.1:40001"  # by absolute path
    assert running_endpoint(other) is None
    run.remove()
    assert running_endpoint(config) is None and not list((tmp_path / "run").iterdir())


def test_a_dead_robots_run_file_is_ignored_and_not_removed_by_another(tmp_path, monkeypatch):
    monkeypatch.setenv("MINIBUS_RUN_DIR", str(tmp_path / "run"))
    config = tmp_path / "robot.yaml"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    run = RunFile(config).write("tcp/127.0.0.1:40002", "mini")
    entry = json.loads(run.path.read_text())
    run.path.write_text(json.dumps({**entry, "pid": int(dead.stdout)}))  # as a killed robot leaves it
    assert running_endpoint(config) is None
    run.remove()  # not this process's file: left alone (a later run of the config may own it)
    assert run.path.exists()


def test_a_free_endpoint_keeps_the_protocol_and_listens_on_loopback():
    assert free_endpoint("tls/127.0.0.1:7447").startswith("tls/127.0.0.1:")
    ep = free_endpoint("tcp/0.0.0.0:7447")
    assert ep.startswith("tcp/127.0.0.1:") and ep != "tcp/127.0.0.1:7447"
