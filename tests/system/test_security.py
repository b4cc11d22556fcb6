"""A secured robot end to end: `minibus security init`, `minibus up --security`, the tools
as the operator, and what an attacker on the same host gets (refused, one line, exit 2)."""

from __future__ import annotations

import json
import re
import signal

import pytest

from tests.system.conftest import REPO, Cli
from tests.system.test_supervisor import DEMO


def _init(cli: Cli, name: str = "security") -> str:
    directory = str(cli.tmp_path / name)
    res = cli.run("security", "init", directory)
    assert res.returncode == 0, res.stderr
    assert "certificates for" in res.stderr
    return directory


def test_secured_robot_runs_its_sim_and_says_where(cli_factory):
    """Every service of config/robot.yaml, in its groups, works with only the rights the
    ACL derived from its declared topics gives it (a missing right stalls the lock-step)."""
    import yaml

    cli = cli_factory(yaml.safe_load((REPO / "config" / "robot.yaml").read_text()))
    directory = _init(cli)
    res = cli.run("up", "--sim", "--steps", "20", "--security", directory, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    # a sim listens on a free port, with the protocol of its secured bus
    assert re.search(r"embedded router on (tls/127\.0\.0\.1:\d+) .*; tools: --connect \1\)", res.stderr), res.stderr[
        -2000:
    ]
    assert "minibus: 20 steps" in res.stderr
    assert "tick_resent" not in res.stderr and "phase_not_acked" not in res.stderr


def test_tools_connect_as_the_operator_and_strangers_are_refused(cli_factory, other_ca_dir):
    cli = cli_factory({**DEMO, "supervisor": {**DEMO["supervisor"], "stop_grace": 5}})
    directory = _init(cli)
    sup = cli.start("up", "--tick", "0.1", "--security", directory)

    def listed():
        res = cli.run("list", "--json", "--timeout", "0.5", "--security", directory)
        rows = [json.loads(line) for line in res.stdout.splitlines() if line.strip()] if res.returncode == 0 else []
        return {r["service"]: r for r in rows if r.get("pid")}

    services = cli.wait_for(
        lambda: sup.poll() is not None or ({"talker", "listener", "clock"} <= set(listed())),
        40,
        "secured services listed",
    )
    assert sup.poll() is None and services is True
    # a stranger: no certificate, or one of another CA, is one line and exit 2
    for extra in ([], ["--security", other_ca_dir]):
        res = cli.run("pub", "feedback", "caress", "5", *extra)
        assert res.returncode == 2, res.stderr
        assert res.stderr.count("\n") == 1 and "no Zenoh router reachable" in res.stderr
    # the operator reads telemetry and injects feedback; the robot kept running meanwhile
    res = cli.run("echo", "expression", "--count", "3", "--timeout", "10", "--json", "--security", directory)
    assert res.returncode == 0, res.stderr
    assert [json.loads(line)["name"] for line in res.stdout.splitlines()] == ["hello"] * 3
    res = cli.run("pub", "feedback", "caress", "5", "--security", directory)
    assert res.returncode == 0, res.stderr
    sup.send_signal(signal.SIGINT)
    _out, err = cli.finish(sup, timeout=30)
    assert sup.returncode == 0, err[-2000:]


@pytest.mark.parametrize(
    "change, secured, message",
    [
        # a per-user ACL merged into bus.zenoh reached every service session too: services
        # reported started, nothing was delivered, phase_not_acked for 60 s, no exit
        (
            {
                "bus": {
                    "zenoh": {
                        "access_control": {
                            "enabled": True,
                            "default_permission": "deny",
                            "subjects": [{"id": "u", "usernames": ["mini"]}],
                        }
                    }
                }
            },
            False,
            "bus.router_zenoh",
        ),
        (
            {"services": [*DEMO["services"], {"name": "stranger", "class": "minibus.testing.demo:Talker"}]},
            True,
            "has no identity for stranger",
        ),
        ({"robot_id": "other"}, True, "is for robot 'systest', not 'other'"),
    ],
)
def test_a_misplaced_acl_or_an_outdated_security_directory_is_one_clear_error(cli_factory, change, secured, message):
    from minibus.run.security import init

    cli = cli_factory(DEMO)
    flags = ["--security", str(init(cli.tmp_path / "security", DEMO).path)] if secured else []
    config = {**DEMO, **change}
    config["bus"] = {**config.get("bus", {}), "mode": "embedded", "endpoint": cli.endpoint}
    cli.config_path.write_text(json.dumps(config))
    res = cli.run("up", "--sim", "--steps", "3", *flags, timeout=60)
    assert res.returncode == 2, res.stderr[-2000:]
    assert message in res.stderr and res.stderr.count("\n") == 1, res.stderr
