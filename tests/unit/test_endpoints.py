"""Run files: how the tools find a ``--sim`` robot listening on a free port."""

import json
import os
import subprocess
import sys

from minibus.run.endpoints import RunFile, _started, free_endpoint, running_endpoint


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


def test_a_run_file_whose_pid_now_belongs_to_another_process_is_ignored(tmp_path, monkeypatch):
    """A robot killed without removing its file, and its pid given to another process (here:
    this test's, alive, but started at another moment): the tools must not connect there."""
    monkeypatch.setenv("MINIBUS_RUN_DIR", str(tmp_path / "run"))
    config = tmp_path / "robot.yaml"
    run = RunFile(config).write("tcp/127.0.0.1:40003", "mini")
    entry = json.loads(run.path.read_text())
    assert isinstance(entry["started"], int)
    assert running_endpoint(config) == "tcp/127.0.0.1:40003"  # the writer itself: its start time matches
    run.path.write_text(json.dumps({**entry, "started": entry["started"] - 1}))
    assert running_endpoint(config) is None
    run.path.write_text(json.dumps({k: v for k, v in entry.items() if k != "started"}))  # an older file
    assert running_endpoint(config) == "tcp/127.0.0.1:40003"


def test_a_free_endpoint_keeps_the_protocol_and_listens_on_loopback():
    assert free_endpoint("tls/127.0.0.1:40999").startswith("tls/127.0.0.1:")
    ep = free_endpoint("tcp/0.0.0.0:40999")
    assert ep.startswith("tcp/127.0.0.1:") and ep != "tcp/127.0.0.1:40999"


def _forge(run, **entry) -> None:
    run.path.write_text(json.dumps({"pid": os.getpid(), "endpoint": "tcp/127.0.0.1:40003", **entry}))


def test_a_forged_or_odd_run_file_is_ignored_not_a_crash_or_a_hang(tmp_path, monkeypatch):
    monkeypatch.setenv("MINIBUS_RUN_DIR", str(tmp_path / "run"))
    config = tmp_path / "robot.yaml"
    run = RunFile(config).write("tcp/127.0.0.1:40003", "mini")
    assert running_endpoint(config) == "tcp/127.0.0.1:40003"
    for pid in (10**20, 0, -1, "x", None):  # 10**20 overflowed os.kill; 0 and -1 are process groups
        _forge(run, pid=pid)
        assert running_endpoint(config) is None, pid
    for endpoint in (7, ["tcp/127.0.0.1:1"], "tcp/" + "x" * 300, "tcp/127.0.0.1:1\x1b[2J\x1b]0;pwn\x07"):
        _forge(run, endpoint=endpoint)
        assert running_endpoint(config) is None, endpoint
    run.path.write_text("[1, 2]")
    assert running_endpoint(config) is None
    run.path.write_text(json.dumps({"pid": os.getpid(), "endpoint": "tcp/127.0.0.1:40003", "pad": "x" * 5000}))
    assert running_endpoint(config) is None  # larger than a run file can be: not read
    run.path.unlink()
    run.path.symlink_to("/dev/zero")  # read whole, this was a MemoryError
    assert running_endpoint(config) is None
    run.path.unlink()
    os.mkfifo(run.path)  # opened for reading, this blocked the tool forever
    assert running_endpoint(config) is None


def test_a_run_directory_others_may_write_is_neither_trusted_nor_written(tmp_path, monkeypatch):
    shared = tmp_path / "shared"
    shared.mkdir()
    monkeypatch.setenv("MINIBUS_RUN_DIR", str(shared))
    config = tmp_path / "robot.yaml"
    run = RunFile(config).write("tcp/127.0.0.1:40004", "mini")
    assert running_endpoint(config) == "tcp/127.0.0.1:40004"
    shared.chmod(0o777)  # as a directory someone else made in /tmp for us
    assert running_endpoint(config) is None
    run.path.unlink()
    RunFile(config).write("tcp/127.0.0.1:40005", "mini")
    assert not run.path.exists()
    shared.chmod(0o700)
    link = tmp_path / "link"
    link.symlink_to(shared)
    monkeypatch.setenv("MINIBUS_RUN_DIR", str(link))
    RunFile(config).write("tcp/127.0.0.1:40006", "mini")
    assert not list(shared.iterdir()) and running_endpoint(config) is None


def test_a_bad_endpoint_in_a_run_file_is_one_line_naming_the_file(tmp_path):
    config = tmp_path / "robot.yaml"
    config.write_text("robot_id: mini\n")
    env = {**os.environ, "MINIBUS_RUN_DIR": str(tmp_path / "run")}
    code = (
        "import os, sys; os.environ.update(MINIBUS_RUN_DIR=sys.argv[1]); "
        "from minibus.run.endpoints import RunFile; RunFile(sys.argv[2]).write('garbage', 'mini')"
    )
    subprocess.run([sys.executable, "-c", code, env["MINIBUS_RUN_DIR"], str(config)], check=True, timeout=30)
    path = json.loads(next((tmp_path / "run").glob("*.json")).read_text())
    path["pid"], path["started"] = os.getpid(), _started(os.getpid())  # the file's robot is alive (this test)
    next((tmp_path / "run").glob("*.json")).write_text(json.dumps(path))
    out = subprocess.run(
        [sys.executable, "-m", "minibus.cli.main", "list", "--config", str(config), "--timeout", "1"],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "run file" in lines[0] and "garbage" in lines[0], out.stderr
