"""The sensor service: polls one sensor adapter in the SENSE phase of every step."""

from __future__ import annotations

import inspect
from typing import Any

from pydantic import Field

from hardware_adapters.base import SensorAdapter, call, load_adapter, open_or_missing
from minibus.bus.schemas import Message, Tick
from minibus.config.devices import DeviceKind
from minibus.errors import ConfigError
from minibus.service import Phase, Pub, QoS, Service, ServiceConfig, Sub, derived


class SensorConfig(ServiceConfig):
    device: str = Field(description="the device kind (minibus.config.devices; the robot spec checks it is known)")
    adapter: str = Field(
        description="package.module:Class of a SensorAdapter, e.g. hardware_adapters.mock.rfid:MockRfid"
    )
    adapter_params: dict[str, Any] = Field(default_factory=dict)
    max_per_poll: int = Field(64, ge=1, description="readings taken from the adapter per poll (touch bursts)")
    kind: DeviceKind | None = derived(None, "the device kind (reading model, sense)")

    @classmethod
    def from_spec(cls, spec, params) -> SensorConfig:
        config = super().from_spec(spec, params)
        if config.device not in spec.registry.sensors():
            raise ValueError(
                "device",
                f"unknown sensor kind {config.device!r}; known: "
                f"{', '.join(spec.registry.sensors())} (add one under `devices:`)",
            )
        return config.model_copy(update={"kind": spec.registry.sensor(config.device)})

    @classmethod
    def reads(cls, spec, params) -> list[str]:
        return [params.get("device")]


class SensorService(Service):
    """Purpose: turns one device (through its adapter) into ``sensor/<device>`` readings.

    Which device is real or mock is one line of config: ``params.adapter``.

    Subscribes: ``clock/tick`` (works on phase SENSE and acknowledges); ``mock/<device>``
    (the device's reading model; latest-wins, FIFO for touch) only when the adapter is a
    mock (it has ``inject``), and forwards each reading to it.

    Publishes: ``sensor/<device>``, on its tick, every reading ``poll(tick.t)`` returns
    (the reading when it changed; touch: every touch). In real time (the last tick had
    mode ``realtime``, or no tick yet) a reading injected into a mock is also polled and
    published at once, stamped with the last tick's ``t`` plus the wall time since (or
    the reading's own ``t`` before any tick), so a stimulus does not wait for the next
    step; it is then not published again on the tick.

    State: the adapter (and the device it holds open); the last tick's mode and time.

    Failure behaviour: an unknown adapter, invalid ``adapter_params``, an adapter for
    another device or a missing device at start is a ConfigError (the child exits 2, no
    restart); with ``minibus up --degraded``, a device that does not open is logged once
    (``device_missing``) and the service runs on without it, publishing nothing, its
    health ``degraded``. A failing read is the adapter's warning (``sensor_read_failed``) and no
    reading, counted in ``errors`` (``minibus list``); an adapter that raises anyway is
    logged (``sensor_poll_failed``), counted in ``errors``, and the step is still
    acknowledged. Invalid ``mock/<device>`` payloads are rejected by the bus (``payload_rejected``, counted in ``rejected``).
    """

    Config = SensorConfig
    phase = Phase.SENSE

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        p = self.config
        self.kind = self.config.kind
        self.model: type[Message] = self.kind.reading
        self.adapter: SensorAdapter = load_adapter(
            p.adapter, SensorAdapter, p.adapter_params, log=self.log.bind(device=p.device), kind=self.kind
        )
        if getattr(self.adapter, "model", None) is not self.model:
            raise ConfigError(
                f"service {self.name!r}: adapter {p.adapter!r} does not read a {p.device} ({self.model.__name__})"
            )
        self.is_mock = callable(getattr(self.adapter, "inject", None))
        self._tick_at = 0.0  # the clock's now() when the last tick came
        self.missing: str | None = None  # why the device did not open (up --degraded: runs on without it)
        self.published = 0

    def publications(self) -> list[Pub]:
        return [Pub(self.keys.sensor(self.config.device), self.model)]

    def subscriptions(self) -> list[Sub]:
        if not self.is_mock:
            return []
        qos = QoS.COMMANDS if self.kind.every_reading else QoS.SENSOR
        return [Sub(self.keys.mock(self.config.device), self.model, self.on_mock, qos)]

    async def on_start(self) -> None:
        self.missing = await open_or_missing(self.adapter, degraded=self.ctx.run.degraded)
        if self.missing is not None:  # up --degraded: run on without the device, and say so
            self.log.warning("device_missing", device=self.config.device, error=self.missing, running="without it")
            return
        self.log.info("adapter_opened", device=self.config.device, adapter=self.config.adapter)

    async def on_stop(self) -> None:
        if self.missing is None:
            await call(self.adapter.close)

    def on_tick(self, tick: Tick):
        self._tick_at = self.clock.now()
        # a sync adapter (every mock) is polled in the tick's handler: the step costs no
        # wake-up of the service's task; an async one returns what is left to await
        return self._poll(tick.t)

    def on_mock(self, reading: Message):
        """Hand ``reading`` to the mock (in the handler when its ``inject`` is sync); in real
        time poll it at once."""
        result = self.adapter.inject(reading)
        if inspect.isawaitable(result) or not self.sim:
            return self._mocked(reading, result)
        return None

    async def _mocked(self, reading: Message, result) -> None:
        if inspect.isawaitable(result):
            await result
        if not self.sim:
            if self.clock.step < 0:  # no tick yet: the reading's own time
                t = reading.t
            else:  # the last tick's time, plus the wall seconds since
                t = self.clock.t + max(0.0, self.clock.now() - self._tick_at)
            await self.poll(t)

    async def poll(self, t: float) -> None:
        """Publish every reading the adapter has at ``t`` (at most ``max_per_poll``)."""
        rest = self._poll(t)
        if rest is not None:
            await rest

    def _poll(self, t: float):
        """:meth:`poll` without a coroutine while the adapter answers synchronously: ``None``
        when done, else an awaitable of the rest (the adapter's ``poll`` is ``async``)."""
        if self.missing is not None:  # no device (up --degraded): no readings, the step goes on
            return None
        key = self.keys.sensor(self.config.device)
        for n in range(self.config.max_per_poll):
            try:
                reading = self.adapter.poll(t)
            except Exception:  # noqa: BLE001 - a broken adapter must not stop the step
                self._poll_failed()
                return None
            if inspect.isawaitable(reading):
                return self._poll_async(t, reading, self.config.max_per_poll - n)
            if reading is None:
                return None
            self.publish(key, reading)
            self.published += 1
        return None

    async def _poll_async(self, t: float, pending, left: int) -> None:
        key = self.keys.sensor(self.config.device)
        for _ in range(left):
            try:
                reading = await pending if pending is not None else await call(self.adapter.poll, t)
            except Exception:  # noqa: BLE001 - a broken adapter must not stop the step
                self._poll_failed()
                return
            pending = None
            if reading is None:
                return
            self.publish(key, reading)
            self.published += 1

    def health(self):
        """The service's health, its ``errors`` counting the adapter's device failures too
        (a camera unplugged, a port gone): ``minibus list`` shows them; its ``state`` is
        ``degraded`` while it runs without its device (``minibus up --degraded``)."""
        health = super().health()
        if self.missing is not None and health.state == "running":
            health = health.model_copy(update={"state": "degraded"})
        failures = getattr(self.adapter, "failures", 0)
        return health.model_copy(update={"errors": health.errors + failures}) if failures else health

    def _poll_failed(self) -> None:
        self.bus.stats.errors += 1
        self.log.exception("sensor_poll_failed", device=self.config.device)
