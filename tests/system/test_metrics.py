"""``minibus up`` with Prometheus metrics: scraped over HTTP while a --sim run goes."""

from __future__ import annotations

import copy
import urllib.request

from prometheus_client.parser import text_string_to_metric_families

from minibus.config.runtime import REPO_ROOT, read_yaml
from minibus.testing import free_port

ROBOT = read_yaml(REPO_ROOT / "config" / "robot.yaml")
SERVICES = {s["name"] for s in ROBOT["services"] if s.get("enabled", True)}


def scrape(port: int) -> dict:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=2) as r:
            text = r.read().decode()
    except OSError:
        return {}
    out: dict = {}
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out


def by_service(m: dict, name: str) -> dict[str, float]:
    return {labels[0][1]: v for (n, labels), v in m.items() if n == name and labels and labels[0][0] == "service"}


def test_metrics_of_a_running_sim_robot(cli_factory):
    port = free_port()
    raw = copy.deepcopy(ROBOT)
    raw["supervisor"].update(health_period=0.2)
    raw["metrics"] = {"enabled": True, "port": port}  # the one config line
    cli = cli_factory(raw)
    cli.up("--sim", "--steps", "200000")  # still running while scraped; killed at the end

    def ready():
        m = scrape(port)
        ins = by_service(m, "minibus_messages_in_total")
        phases = {
            dict(labels)["phase"] for (n, labels), v in m.items() if n == "minibus_step_phase_seconds_count" and v > 0
        }
        ok = SERVICES <= set(ins) and m.get(("minibus_step", ()), 0) > 20 and phases
        return m if ok else None

    m = cli.wait_for(ready, 75, "metrics of every service, a state and the phases")
    up = by_service(m, "minibus_service_up")
    assert all(up[s] == 1 for s in SERVICES | {"clock"})
    assert all(v == 0 for v in by_service(m, "minibus_errors_total").values())
    assert all(v == 0 for v in by_service(m, "minibus_restarts_total").values())
    assert by_service(m, "minibus_messages_out_total")["dopamine"] > 20  # dopamine/* and motivation every step
    ins = by_service(m, "minibus_messages_in_total")
    assert all(ins[s] > 0 for s in ("perception", "homeostasis", "dopamine", "arbiter", "clock")), ins
    assert 0 <= m[("minibus_wellbeing", ())] <= 100
    deficits = {dict(labels)["deficit"] for (n, labels) in m if n == "minibus_deficit"}
    assert deficits == {p["deficit"] for p in ROBOT["processes"]}
    phases = {dict(labels)["phase"] for (n, labels) in m if n == "minibus_step_phase_seconds_count"}
    assert {"world", "sense", "perceive", "value"} <= phases
    value = dict(m)[("minibus_step_phase_seconds_sum", (("phase", "value"),))]
    assert value > 0
    # later scrapes see the run go on
    step = m[("minibus_step", ())]
    cli.wait_for(lambda: scrape(port).get(("minibus_step", ()), 0) > step, 30, "the step to advance")
