"""The Prometheus exporter's state, rendered as a scrape would see it (no bus, no HTTP)."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, generate_latest
from prometheus_client.parser import text_string_to_metric_families

from minibus.bus.schemas import Health, HomeostasisState
from minibus.config.runtime import MetricsSettings
from minibus.observe.metrics import MetricsState


def scrape(state: MetricsState) -> dict[tuple[str, tuple], float]:
    registry = CollectorRegistry()
    registry.register(state)
    out = {}
    for family in text_string_to_metric_families(generate_latest(registry).decode()):
        for s in family.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out


def health(service: str, **counters) -> Health:
    return Health(service=service, pid=1, host="h", started_at=0.0, uptime=2.5, **counters)


def test_state_renders_counters_wellbeing_and_liveness():
    state = MetricsState()
    assert scrape(state) == {}  # nothing heard, nothing made up
    state.on_alive("dopamine", True)
    state.on_health(health("dopamine", msgs_in=10, msgs_out=7, rejected=2, dropped=1, errors=3, restarts=1))
    state.on_health(health("dopamine", msgs_in=12, msgs_out=9, rejected=2, dropped=1, errors=3, restarts=1))
    state.on_alive("arbiter", True)
    state.on_state(HomeostasisState(step=5, t=5.0, deficits={"hunger": 40.0, "thirst": 20.0}, wellbeing=70.0))
    state.on_state(HomeostasisState(step=4, t=4.0, deficits={"hunger": 1.0}, wellbeing=1.0))  # older: ignored
    m = scrape(state)
    d = (("service", "dopamine"),)
    assert m[("minibus_messages_in_total", d)] == 12 and m[("minibus_messages_out_total", d)] == 9
    assert m[("minibus_messages_rejected_total", d)] == 2 and m[("minibus_messages_dropped_total", d)] == 1
    assert m[("minibus_errors_total", d)] == 3 and m[("minibus_restarts_total", d)] == 1
    assert m[("minibus_uptime_seconds", d)] == 2.5
    assert m[("minibus_service_up", d)] == 1 and m[("minibus_service_up", (("service", "arbiter"),))] == 1
    assert ("minibus_messages_in_total", (("service", "arbiter"),)) not in m  # no heartbeat heard yet
    assert m[("minibus_wellbeing", ())] == 70.0 and m[("minibus_step", ())] == 5
    assert m[("minibus_deficit", (("deficit", "hunger"),))] == 40.0
    state.on_alive("dopamine", False)
    assert scrape(state)[("minibus_service_up", d)] == 0


def test_metrics_are_off_and_on_loopback_by_default():
    s = MetricsSettings()
    assert (s.enabled, s.host) == (False, "127.0.0.1")
