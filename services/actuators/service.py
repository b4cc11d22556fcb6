"""The actuator service: applies ``actuator/<kind>`` commands to one actuator adapter."""

from __future__ import annotations

import inspect
from typing import Any

from pydantic import Field

from hardware_adapters.base import ActuatorAdapter, call, load_adapter, open_or_missing
from minibus.bus.schemas import ActuatorCommand
from minibus.errors import ConfigError
from minibus.service import QoS, Service, ServiceConfig, Sub


class ActuatorConfig(ServiceConfig):
    kind: str = Field(description="the actuator kind (minibus.config.devices.ACTUATOR_KINDS), checked to be known")
    adapter: str = Field(
        description="package.module:Class of an ActuatorAdapter, e.g. hardware_adapters.mock.actuators:MockLeds"
    )
    adapter_params: dict[str, Any] = Field(default_factory=dict)

    @classmethod
    def from_spec(cls, spec, params) -> ActuatorConfig:
        config = super().from_spec(spec, params)
        if config.kind not in spec.registry.actuators():
            raise ValueError(
                "kind", f"unknown actuator kind {config.kind!r}; known: {', '.join(spec.registry.actuators())}"
            )
        return config


class ActuatorService(Service):
    """Purpose: drives one actuator (LEDs, eyes, speaker or motors) through its adapter.

    Which adapter (mock or real) is one line of config: ``params.adapter``.

    Subscribes: ``actuator/<kind>`` (``ActuatorCommand``, FIFO: every command, in order).
    Publishes: nothing but its health; the adapter drives or records the device.
    State: the adapter (and the device it holds open); ``applied``, commands applied.

    Failure behaviour: an unknown adapter, invalid ``adapter_params``, an adapter for
    another kind or a missing device at start is a ConfigError (the child exits 2, no
    restart); with ``minibus up --degraded``, a device that does not open is logged once
    (``device_missing``), its health is ``degraded`` and its commands go nowhere. A command whose ``kind`` is not this service's is skipped with an
    ``actuator_kind_mismatch`` warning; a write that fails is the adapter's warning
    (``actuator_write_failed``); an adapter that raises is logged (``actuator_failed``)
    and counted in ``errors``. Invalid payloads are rejected by the bus. Not stepped: it
    acts as soon as a command arrives, in both modes.
    """

    Config = ActuatorConfig

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        p = self.config
        self.adapter: ActuatorAdapter = load_adapter(
            p.adapter, ActuatorAdapter, p.adapter_params, log=self.log.bind(device=p.kind)
        )
        if self.adapter.kind and self.adapter.kind != p.kind:
            raise ConfigError(f"service {self.name!r}: adapter {p.adapter!r} drives {self.adapter.kind}, not {p.kind}")
        self.applied = 0
        self.missing: str | None = None  # why the device did not open (up --degraded: runs on without it)

    def subscriptions(self) -> list[Sub]:
        return [Sub(self.keys.actuator(self.config.kind), ActuatorCommand, self.on_command, QoS.COMMANDS)]

    async def on_start(self) -> None:
        self.missing = await open_or_missing(self.adapter, degraded=self.ctx.run.degraded)
        if self.missing is not None:  # up --degraded: run on without the device, and say so
            self.log.warning("device_missing", device=self.config.kind, error=self.missing, running="without it")
            return
        self.log.info("adapter_opened", device=self.config.kind, adapter=self.config.adapter)

    async def on_stop(self) -> None:
        if self.missing is None:
            await call(self.adapter.close)

    def health(self):
        """The service's health; ``degraded`` while it runs without its device (``up --degraded``)."""
        health = super().health()
        if self.missing is not None and health.state == "running":
            return health.model_copy(update={"state": "degraded"})
        return health

    def on_command(self, command: ActuatorCommand):
        """Apply ``command``: in the handler for a sync adapter (every mock: no wake-up of
        the service's task), or returning what is left to await for an async one."""
        if command.kind != self.config.kind:
            self.log.warning(
                "actuator_kind_mismatch", kind=command.kind, expected=self.config.kind, command=command.command
            )
            return None
        if self.missing is not None:  # no device (up --degraded): the command goes nowhere
            return None
        try:
            result = self.adapter.apply(command)
        except Exception:  # noqa: BLE001 - a broken adapter must not stop the service
            self._apply_failed(command)
            return None
        if inspect.isawaitable(result):
            return self._applied_later(command, result)
        self.applied += 1
        return None

    async def _applied_later(self, command: ActuatorCommand, result) -> None:
        try:
            await result
        except Exception:  # noqa: BLE001 - a broken adapter must not stop the service
            self._apply_failed(command)
            return
        self.applied += 1

    def _apply_failed(self, command: ActuatorCommand) -> None:
        self.bus.stats.errors += 1
        self.log.exception("actuator_failed", command=command.command)
