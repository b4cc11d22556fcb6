"""``minibus up`` end to end, in subprocesses: supervision, listing, restart, clean stop."""

from __future__ import annotations

import signal
import time

import pytest

from minibus.testing import poll_until
from tests.system.conftest import pid_alive

DEMO = {
    "robot_id": "systest",
    "supervisor": {
        "max_restarts": 3,
        "window": 30,
        "backoff_initial": 0.1,
        "backoff_max": 0.5,
        "stop_grace": 3,
        "health_period": 0.2,
    },
    "clock": {"dt": 1.0},
    "services": [
        {"name": "talker", "class": "minibus.testing.demo:Talker", "stepped": True},
        {"name": "listener", "class": "minibus.testing.demo:Listener", "stepped": True, "params": {"log_every": 1}},
    ],
}


def test_up_lists_services_restarts_killed_child_and_stops_cleanly(cli_factory):
    cli = cli_factory(DEMO)
    sup = cli.up("--tick", "0.1")
    # Both children and the clock announce themselves with pid and counters.
    services = cli.wait_for(
        lambda: (
            (s := cli.services())
            and {"talker", "listener", "clock"} <= set(s)
            and all(s[n].get("pid") for n in ("talker", "listener"))
            and s
        ),
        20,
        "services listed",
    )
    old_pid = services["talker"]["pid"]
    assert services["listener"]["restarts"] == 0
    cli.wait_for(lambda: cli.services().get("listener", {}).get("msgs_in", 0) > 0, 10, "listener hears talker")

    # kill -9 one child: the supervisor restarts it with a new pid and a restart count.
    import os

    os.kill(old_pid, signal.SIGKILL)
    restarted = cli.wait_for(
        lambda: (t := cli.services().get("talker")) and t.get("pid") not in (None, old_pid) and t,
        20,
        "talker restarted",
    )
    assert restarted["restarts"] == 1
    assert not pid_alive(old_pid)

    # SIGINT stops everything: exit 0, no child left behind.
    pids = [p["pid"] for p in cli.services().values() if p.get("pid") and p["service"] != "clock"]
    assert len(pids) == 2
    sup.send_signal(signal.SIGINT)
    out, err = cli.finish(sup, timeout=20)
    assert sup.returncode == 0, err
    poll_until(
        lambda: not any(pid_alive(p) for p in pids),
        5,
        "every child gone",
        seen=lambda: [p for p in pids if pid_alive(p)],
        interval=0.1,
    )
    assert "service_stopped" in err


def test_sim_run_finishes_lockstepped(cli_factory):
    cli = cli_factory(DEMO)
    res = cli.run("up", "--sim", "--steps", "30", "--log-level", "info", timeout=60)
    assert res.returncode == 0, res.stderr
    heard = [line for line in res.stderr.splitlines() if " heard " in line]
    assert len(heard) == 30  # one expression per step, every one heard before the run ended
    assert "step=29" in heard[-1]


def test_crashing_service_makes_supervisor_give_up(cli_factory):
    config = {
        **DEMO,
        "services": [{"name": "crasher", "class": "minibus.testing.demo:Crasher", "params": {"after": 0.05}}],
    }
    cli = cli_factory(config)
    res = cli.run("up", "--tick", "0.1", timeout=60)
    assert res.returncode == 1
    assert "keeps crashing" in res.stderr
    assert res.stderr.count("child_started") == 4  # first start + max_restarts (3)


@pytest.mark.parametrize(
    "services, message",
    [
        ([{"name": "x", "class": "minibus.testing.demo:Nope"}], "cannot load service class"),
        # checked at load, with its path in the file (was: the child's "invalid params" once started)
        (
            [{"name": "x", "class": "minibus.testing.demo:Talker", "params": {"wrod": "hi"}}],
            "services.x.params: wrod: unknown key",
        ),
    ],
)
def test_bad_service_config_is_one_clear_error(cli_factory, services, message):
    cli = cli_factory({**DEMO, "services": services})
    res = cli.run("up", "--tick", "0.1", timeout=60)
    assert res.returncode == 2
    assert message in res.stderr and res.stderr.count("\n") == 1
    assert "Traceback" not in res.stderr


def test_cli_user_errors_are_one_line(cli_factory):
    cli = cli_factory(DEMO)
    for args in (["list"], ["echo", "dopamine", "--timeout", "1"], ["pub", "stimulus", "broccoli", "--on"]):
        res = cli.run(*args)  # nothing is listening on the endpoint
        assert res.returncode == 2, (args, res.stderr)
        assert "no Zenoh router reachable" in res.stderr and "Traceback" not in res.stderr
    res = cli.run("echo", "nope")
    assert res.returncode == 2 and "unknown topic 'nope'" in res.stderr
    res = cli.run("up", "--sim")
    assert res.returncode == 2 and "--sim needs --steps" in res.stderr
    res = cli.run("up", "--sim", "--steps", "5", "--seed", "-1")
    assert res.returncode == 2 and "a seed is a whole number >= 0" in res.stderr
    res = cli.run("up", "--sim", "--steps", "5", "--summary-json", "/proc/no/such/dir/s.json")
    assert res.returncode == 2 and "--summary-json: cannot create" in res.stderr
    state = cli.tmp_path / "state"
    state.mkdir()
    (state / "dopamine.npz").write_bytes(b"learned")
    (cli.tmp_path / "model.npz").write_bytes(b"trained")
    res = cli.run("up", "--state", str(state), "--model", str(cli.tmp_path / "model.npz"))
    assert res.returncode == 2 and "holds what the robot has learned since its model" in res.stderr
    res = cli.run("list", "--connect", "bogus")
    assert res.returncode == 2 and "not of the form proto/address:port" in res.stderr
    res = cli.run("up", "--config", "/nonexistent.yaml", config=False)
    assert res.returncode == 2 and "cannot read config /nonexistent.yaml: No such file" in res.stderr
    # a model that is not one: one line before any service starts (a child died on it, 4 lines, 13 s later)
    res = cli.run("up", "--sim", "--steps", "3", "--model", str(cli.tmp_path / "model.npz"), config=False)
    assert res.returncode == 2 and "is corrupt or not a model" in res.stderr
    assert res.stderr.count("\n") == 1 and "robot 'mini' up" not in res.stderr


def test_pub_and_echo_round_trip(cli_factory):
    cli = cli_factory(DEMO)
    cli.up("--tick", "0.2")
    echo = cli.start("echo", "sensor/rfid", "--json", "--count", "1", "--timeout", "15")
    time.sleep(1.0)  # let echo subscribe
    pub = cli.run("pub", "sensor", "rfid", "broccoli", "--repeat", "3", "--interval", "0.2")
    assert pub.returncode == 0, pub.stderr
    out, err = cli.finish(echo, timeout=20)
    assert echo.returncode == 0, err
    assert '"tag": "broccoli"' in out
    bad = cli.run("pub", "sensor", "photosensor", "7")
    assert bad.returncode == 2 and "less than or equal to 1" in bad.stderr


def test_up_joins_an_existing_router_with_connect(cli_factory):
    from minibus.testing import Router

    cli = cli_factory(DEMO)
    with Router() as router:  # stands for a zenohd on another machine
        res = cli.run("up", "--connect", router.endpoint, "--sim", "--steps", "20", "--log-level", "info", timeout=60)
    assert res.returncode == 0, res.stderr
    assert f"client of {router.endpoint}" in res.stderr
    assert sum(" heard " in line for line in res.stderr.splitlines()) == 20


def test_echo_and_list_stop_quietly_when_their_reader_goes(cli_factory):
    import subprocess

    cli = cli_factory(DEMO)
    cli.up("--tick", "0.1")
    for args in (["echo", "expression", "--json"], ["list"]):
        proc = subprocess.Popen(
            cli.argv(*args, "--config", str(cli.config_path)),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=cli.tmp_path,
            env=cli.env,
        )
        try:
            assert proc.stdout.readline()  # like `| head -1`: read a line, then go
            proc.stdout.close()
            assert proc.wait(timeout=15) == 0, args
            assert "Traceback" not in proc.stderr.read()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(5)
