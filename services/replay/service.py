"""The replay input service: a recording's inputs, step by step, in place of the world.

Purpose
    For ``minibus replay`` (the robot without the services that bring the world in:
    :data:`minibus.record.replay.INPUT_SERVICES`): publishes what the recording says came
    in for each step (:func:`minibus.record.replay.plan_inputs`), payloads byte for byte.
Subscribes
    clock ticks of its phase (SENSE, stepped).
Publishes
    on the tick of step ``n``: the recorded ``sensor/<kind>``, ``user/profile``,
    injected ``stimulus/<name>`` and injected ``feedback`` of step ``n``, in recorded
    order, on their keys under this robot's prefix; then it acknowledges.
State
    The plan (step -> inputs), read from the recording at start. Failure: a recording that
    cannot be read is a ConfigError on start (the child exits 2)."""

from __future__ import annotations

import zenoh

from minibus.bus.schemas import Tick
from minibus.errors import ConfigError, UserError
from minibus.record.recording import open_recording
from minibus.record.replay import REPLAY_PHASE, plan_inputs
from minibus.service import Service, ServiceConfig, derived


class ReplayConfig(ServiceConfig):
    file: str
    feedback_devices: tuple[str, ...] = derived((), "the devices whose touches are feedback")

    @classmethod
    def from_spec(cls, spec, params) -> ReplayConfig:
        config = super().from_spec(spec, params)
        return config.model_copy(update={"feedback_devices": tuple(spec.feedback_devices)})

    @classmethod
    def reads(cls, spec, params) -> list[str]:
        return spec.registry.sensors()  # it brings every device's recorded readings


class ReplayInputs(Service):
    """Publishes a recording's inputs in place of the simulated user, the sensors and the
    user profiles; params ``file``: the recording."""

    Config = ReplayConfig
    phase = REPLAY_PHASE

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.plan: dict[int, list[tuple[str, bytes]]] = {}
        self._pubs: dict[str, zenoh.Publisher] = {}
        self.published = 0

    async def on_start(self) -> None:
        try:
            self.plan = plan_inputs(open_recording(self.config.file).messages(), list(self.config.feedback_devices))
        except UserError as exc:
            raise ConfigError(f"replay: {exc}") from None
        self.log.info("replay_plan", steps=len(self.plan), inputs=sum(map(len, self.plan.values())))

    def on_tick(self, tick: Tick) -> None:
        for rel, data in self.plan.pop(tick.step, []):
            key = f"{self.keys.prefix}/{rel}"
            pub = self._pubs.get(key)
            if pub is None:
                pub = self._pubs[key] = self.bus.session.declare_publisher(
                    key, congestion_control=zenoh.CongestionControl.BLOCK
                )
            pub.put(data)
            self.bus.stats.msgs_out += 1
            self.published += 1

    async def on_stop(self) -> None:
        for pub in self._pubs.values():
            try:
                pub.undeclare()
            except Exception:  # noqa: BLE001 - gone with the session
                pass
        self._pubs.clear()
