"""``minibus graph`` and ``minibus hz`` against a running robot (fast real-time steps)."""

from __future__ import annotations

import copy
import json

from minibus.config.runtime import REPO_ROOT, read_yaml

ROBOT = read_yaml(REPO_ROOT / "config" / "robot.yaml")
SERVICES = {s["name"] for s in ROBOT["services"] if s.get("enabled", True)}


def test_graph_and_hz_of_a_running_robot(cli_factory, tmp_path):
    raw = copy.deepcopy(ROBOT)
    raw["supervisor"].update(health_period=0.2)
    cli = cli_factory(raw)
    # fast real-time steps: a full-speed --sim run would take the CPUs from the tools watching it
    cli.up("--tick", "0.05", "--state", str(tmp_path / "state"))

    def graph():
        res = cli.run("graph", "--json", "--all", "--timeout", "3", timeout=60)
        assert res.returncode == 0, res.stderr
        g = json.loads(res.stdout)
        answered = {s["service"] for s in g["services"] if s["class"]}
        # and all alive in the same graph: its liveliness query and its topics query are
        # two, each bounded by --timeout, and on a loaded machine one can miss a reply
        alive = all(s["alive"] for s in g["services"])
        return g if SERVICES <= answered and alive and "motivation" in {t["key"] for t in g["topics"]} else None

    g = cli.wait_for(graph, 60, "every service's topics, every service alive")
    services = {s["service"]: s for s in g["services"]}
    assert SERVICES | {"clock"} <= set(services) and all(s["alive"] for s in services.values())
    topics = {t["key"]: t for t in g["topics"]}
    assert topics["motivation"]["publishers"] == ["dopamine"] and topics["motivation"]["subscribers"] == ["arbiter"]
    assert topics["decision"]["subscribers"] == ["drink", "eat", "idle_motion", "play", "sleep"]
    assert set(topics["clock/tick/*"]["subscribers"]) >= {"dopamine", "perception", "homeostasis", "simuser"}
    assert topics["sensor/rfid"] == {"key": "sensor/rfid", "publishers": ["rfid"], "subscribers": ["perception"]}
    # every key a service was seen publishing is one its class declares (Service.topics, as the ACL)
    assert all(s["class"] and s["undeclared"] == [] for s in services.values()), {
        n: s["undeclared"] for n, s in services.items() if s["undeclared"]
    }
    assert services["perception"]["publishes"] == [
        "clock/ack/perception",
        "feedback",
        "health/perception",
        "perception",
        "stimulus/*",
    ]
    res = cli.run("graph", timeout=60)
    assert res.returncode == 0 and "health/" not in res.stdout and "motivation" in res.stdout

    res = cli.run("hz", "dopamine/eat", "--count", "20", "--json", timeout=60)
    assert res.returncode == 0, res.stderr
    final = json.loads(res.stdout.splitlines()[-1])
    assert final["count"] >= 20 and final["keys"] == 1 and final["rate"] > 1
    assert 100 < final["size_min"] <= final["size_max"] < 1000  # a Dopamine message's JSON
