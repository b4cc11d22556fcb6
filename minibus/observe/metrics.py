"""Prometheus metrics of a running robot: ``minibus up --metrics PORT`` (or ``metrics:`` config).

Off by default. When enabled, the supervisor serves ``http://HOST:PORT/metrics``
(prometheus-client's text format, ``127.0.0.1`` unless ``metrics.host`` says otherwise),
read from the bus by the supervisor's own session: per service (``service`` label)
``minibus_service_up`` (its liveliness token) and the counters of its latest ``Health``
heartbeat (``minibus_messages_{in,out,rejected,dropped}_total``, ``minibus_errors_total``,
``minibus_restarts_total``, ``minibus_uptime_seconds``; they restart at 0 with the
service); for the robot ``minibus_wellbeing``, ``minibus_deficit{deficit}``,
``minibus_step`` and the histogram ``minibus_step_phase_seconds{phase}``.

:class:`MetricsState` is the pure part (what was heard, rendered as metric families);
:class:`MetricsServer` binds the HTTP port (a taken port is a one-line error) and
:meth:`MetricsServer.attach` subscribes a :class:`~minibus.bus.Bus` to feed it.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator

from minibus.bus.schemas import Health, HomeostasisState
from minibus.config.runtime import MetricsSettings  # noqa: F401 - the section this module serves
from minibus.errors import UserError

PHASE_BUCKETS = (0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5)
COUNTERS = (
    ("msgs_in", "messages_in", "messages a service accepted (valid)"),
    ("msgs_out", "messages_out", "messages a service published"),
    ("rejected", "messages_rejected", "invalid payloads a service rejected"),
    ("dropped", "messages_dropped", "messages a service dropped (queue policy)"),
    ("errors", "errors", "handler and step errors of a service"),
    ("restarts", "restarts", "times the supervisor restarted the service"),
)


class MetricsState:
    """What the exporter has heard; rendered on each scrape (any thread)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.health: dict[str, Health] = {}
        self.alive: dict[str, bool] = {}
        self.state: HomeostasisState | None = None

    def on_health(self, msg: Health) -> None:
        with self._lock:
            self.health[msg.service] = msg

    def on_alive(self, service: str, alive: bool) -> None:
        with self._lock:
            self.alive[service] = alive

    def on_state(self, msg: HomeostasisState) -> None:
        with self._lock:
            if self.state is None or msg.step >= self.state.step:
                self.state = msg

    def collect(self) -> Iterator:
        """prometheus-client's collector protocol: the metric families of the state now."""
        from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

        with self._lock:
            health, alive, state = dict(self.health), dict(self.alive), self.state
        up = GaugeMetricFamily(
            "minibus_service_up", "1 while the service's liveliness token is alive", labels=["service"]
        )
        for name in sorted(set(alive) | set(health)):
            up.add_metric([name], 1.0 if alive.get(name) else 0.0)
        yield up
        for field, metric, doc in COUNTERS:
            family = CounterMetricFamily(f"minibus_{metric}", doc, labels=["service"])
            for name, h in sorted(health.items()):
                family.add_metric([name], float(getattr(h, field)))
            yield family
        uptime = GaugeMetricFamily("minibus_uptime_seconds", "uptime of a service", labels=["service"])
        for name, h in sorted(health.items()):
            uptime.add_metric([name], h.uptime)
        yield uptime
        if state is not None:
            yield GaugeMetricFamily("minibus_wellbeing", "the robot's well-being, 0..100", value=state.wellbeing)
            deficits = GaugeMetricFamily(
                "minibus_deficit", "deficit of each internal process, 0..100", labels=["deficit"]
            )
            for name, value in sorted(state.deficits.items()):
                deficits.add_metric([name], value)
            yield deficits
            yield GaugeMetricFamily("minibus_step", "step of the latest homeostasis state", value=state.step)


class MetricsServer:
    """The HTTP endpoint and its registry; :meth:`attach` feeds it from a bus."""

    def __init__(self, settings: MetricsSettings) -> None:
        from prometheus_client import CollectorRegistry, Histogram, start_http_server

        self.settings = settings
        self.state = MetricsState()
        self.registry = CollectorRegistry(auto_describe=True)
        self.registry.register(self.state)
        self.phase_seconds = Histogram(
            "minibus_step_phase_seconds",
            "wall time of one phase of a step: tick sent to every acknowledgement",
            ["phase"],
            registry=self.registry,
            buckets=PHASE_BUCKETS,
        )
        try:
            self._httpd, self._thread = start_http_server(settings.port, settings.host, registry=self.registry)
        except OSError as exc:
            raise UserError(f"cannot serve metrics on {settings.host}:{settings.port}: {exc.strerror or exc}") from None
        self.port = self._httpd.server_address[1]

    @property
    def url(self) -> str:
        return f"http://{self.settings.host}:{self.port}/metrics"

    def attach(self, bus) -> None:
        """Subscribe ``bus`` (started) to the heartbeats, the state and the liveliness tokens."""
        keys = bus.keys
        bus.subscribe(keys.health("*"), Health, self.state.on_health, maxsize=10_000)
        bus.subscribe(keys.homeostasis_state(), HomeostasisState, self.state.on_state, policy="latest")
        bus.subscribe_liveliness(
            keys.alive("*"), lambda k, alive: self.state.on_alive(keys.service_of(k, "alive"), alive)
        )

    def observe_phase(self, phase: int, seconds: float) -> None:
        """The clock's hook: one phase of one step took ``seconds``."""
        from minibus.service import Phase

        try:
            name = Phase(phase).name.lower()
        except ValueError:
            name = str(phase)
        self.phase_seconds.labels(name).observe(seconds)

    def close(self) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=5.0)
