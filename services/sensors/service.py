"""The sensor service: polls one sensor adapter in the SENSE phase of every step."""

from __future__ import annotations

import asyncio
import inspect
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from hardware_adapters.base import SensorAdapter, call, load_adapter
from minibus.bus import Policy
from minibus.config.devices import DeviceKind
from minibus.errors import ConfigError
from minibus.bus.schemas import Message, Tick
from minibus.service import Phase, Service, Sub


@dataclass(frozen=True)
class SensorSettings:
    """What a sensor service takes from the robot spec: its device kind (reading model, sense)."""

    kind: DeviceKind


class SensorParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    device: str = Field(description="the device kind (minibus.config.devices; the robot spec checks it is known)")
    adapter: str = Field(description="package.module:Class of a SensorAdapter, e.g. hardware_adapters.mock.rfid:MockRfid")
    adapter_params: dict[str, Any] = Field(default_factory=dict)
    max_per_poll: int = Field(64, ge=1, description="readings taken from the adapter per poll (touch bursts)")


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
    restart). A failing read is the adapter's warning (``sensor_read_failed``) and no
    reading; an adapter that raises anyway is logged (``sensor_poll_failed``), counted in
    ``errors``, and the step is still acknowledged. Invalid ``mock/<device>`` payloads
    are rejected by the bus (``payload_rejected``, counted in ``rejected``).
    """

    Params = SensorParams
    Settings = SensorSettings
    spec_role = "sensor"
    stepped = True
    phase = Phase.SENSE

    @classmethod
    def narrow(cls, spec, params: SensorParams) -> SensorSettings:
        try:
            return SensorSettings(spec.registry.sensor(params.device))
        except KeyError as exc:
            raise ValueError(exc.args[0]) from None

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        p = self.params
        self.kind = self.settings.kind
        self.model: type[Message] = self.kind.reading
        self.adapter: SensorAdapter = load_adapter(p.adapter, SensorAdapter, p.adapter_params,
                                                   log=self.log.bind(device=p.device), kind=self.kind)
        if getattr(self.adapter, "model", None) is not self.model:
            raise ConfigError(f"service {self.name!r}: adapter {p.adapter!r} does not read a {p.device} "
                              f"({self.model.__name__})")
        self.is_mock = callable(getattr(self.adapter, "inject", None))
        self.mode: str | None = None  # of the last tick seen
        self._tick_t: float | None = None
        self._tick_at = 0.0
        self.published = 0

    def publications(self) -> list[str]:
        return [self.keys.sensor(self.params.device)]

    def subscriptions(self) -> list[Sub]:
        if not self.is_mock:
            return []
        policy = Policy.FIFO if self.kind.every_reading else Policy.LATEST
        return [Sub(self.keys.mock(self.params.device), self.model, self.on_mock, policy=policy)]

    async def on_start(self) -> None:
        await call(self.adapter.open)
        self.log.info("adapter_opened", device=self.params.device, adapter=self.params.adapter)

    async def on_stop(self) -> None:
        await call(self.adapter.close)

    def on_tick(self, tick: Tick):
        self.mode, self._tick_t = tick.mode, tick.t
        self._tick_at = asyncio.get_running_loop().time()
        # a sync adapter (every mock) is polled in the tick's handler: the step costs no
        # wake-up of the service's task; an async one returns what is left to await
        return self._poll(tick.t)

    def on_mock(self, reading: Message):
        """Hand ``reading`` to the mock (in the handler when its ``inject`` is sync); in real
        time poll it at once."""
        result = self.adapter.inject(reading)
        if inspect.isawaitable(result) or self.mode in (None, "realtime"):
            return self._mocked(reading, result)
        return None

    async def _mocked(self, reading: Message, result) -> None:
        if inspect.isawaitable(result):
            await result
        if self.mode in (None, "realtime"):
            if self._tick_t is None:
                t = reading.t
            else:
                t = self._tick_t + max(0.0, asyncio.get_running_loop().time() - self._tick_at)
            await self.poll(t)

    async def poll(self, t: float) -> None:
        """Publish every reading the adapter has at ``t`` (at most ``max_per_poll``)."""
        rest = self._poll(t)
        if rest is not None:
            await rest

    def _poll(self, t: float):
        """:meth:`poll` without a coroutine while the adapter answers synchronously: ``None``
        when done, else an awaitable of the rest (the adapter's ``poll`` is ``async``)."""
        key = self.keys.sensor(self.params.device)
        for n in range(self.params.max_per_poll):
            try:
                reading = self.adapter.poll(t)
            except Exception:  # noqa: BLE001 - a broken adapter must not stop the step
                self._poll_failed()
                return None
            if inspect.isawaitable(reading):
                return self._poll_async(t, reading, self.params.max_per_poll - n)
            if reading is None:
                return None
            self.publish(key, reading)
            self.published += 1
        return None

    async def _poll_async(self, t: float, pending, left: int) -> None:
        key = self.keys.sensor(self.params.device)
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

    def _poll_failed(self) -> None:
        self.bus.stats.errors += 1
        self.log.exception("sensor_poll_failed", device=self.params.device)
