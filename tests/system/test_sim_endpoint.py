"""``minibus up --sim`` listens on a free port; real time keeps the configured endpoint.

Seen before: ``--sim`` bound the config's ``bus.endpoint`` (Zenoh's default port unless set), so
it failed whenever anything else held that port (a second robot, a ROS 2 rmw_zenohd).
Here the config's port is held by a plain socket of the test for the whole test.
"""

from __future__ import annotations

import json
import re
import signal
import socket

from tests.system.test_supervisor import DEMO

ROUTER_LINE = re.compile(
    r"^minibus: robot 'systest' up .* the embedded router on tcp/127\.0\.0\.1:(\d+) "
    r"\(simulation, .*; tools: --connect (tcp/127\.0\.0\.1:\d+)\)$"
)


def _hold(port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", port))
    sock.listen()
    return sock


def test_sim_runs_while_the_configured_port_is_taken_and_tools_find_it(cli_factory, tmp_path):
    cli = cli_factory(DEMO)
    cli.env["MINIBUS_RUN_DIR"] = str(tmp_path / "run")
    with _hold(cli.port):
        # a long run: `minibus list` of the same config finds it without --connect (its run
        # file), and the --connect of its first line reaches it from anywhere
        sup = cli.start("up", "--sim", "--steps", "200000")
        services = cli.wait_for(
            lambda: (
                (s := cli.services())
                and {"talker", "listener", "clock"} <= set(s)
                and s["listener"].get("msgs_in", 0) > 5
                and s
            ),
            30,
            "the sim robot stepping, listed through its run file",
        )
        assert services["listener"]["state"] == "running"
        first = [ln for ln in sup.err_path.read_text().splitlines() if ln.startswith("minibus:")][0]
        match = ROUTER_LINE.match(first)
        assert match, first
        assert int(match.group(1)) != cli.port and match.group(2) == f"tcp/127.0.0.1:{match.group(1)}"
        listed = cli.run("list", "--json", "--timeout", "0.5", "--connect", match.group(2))
        assert listed.returncode == 0, listed.stderr
        assert "talker" in {json.loads(line)["service"] for line in listed.stdout.splitlines() if line.strip()}
        sup.send_signal(signal.SIGINT)
        cli.finish(sup, timeout=20)
        assert sup.returncode == 0
        assert not list((tmp_path / "run").glob("*.json"))  # the run file goes with the robot

        inproc = cli.run("up", "--sim", "--steps", "5", "--in-process", timeout=60)  # the same in one process
        assert inproc.returncode == 0, inproc.stderr[-2000:]
        assert re.search(
            r"up in one process, the embedded router on (tcp/127\.0\.0\.1:\d+) .*; "
            r"tools: --connect \1\)",
            inproc.stderr,
        ), inproc.stderr[-2000:]


def test_real_time_keeps_the_configured_endpoint(cli_factory):
    cli = cli_factory(DEMO)
    with _hold(cli.port):
        res = cli.run("up", "--steps", "2", "--tick", "0.05", timeout=60)
    assert res.returncode == 2
    assert f"cannot start the embedded Zenoh router on {cli.endpoint}" in res.stderr
