"""The replay input service: a recording's inputs, step by step, in place of the world.

Purpose
    ``minibus replay`` runs the robot without the services that bring the world in
    (simulated user, sensors, user profiles: :data:`minibus.record.replay.INPUT_SERVICES`);
    this service publishes instead what the recording says came in for each step
    (:func:`minibus.record.replay.plan_inputs`), payloads byte for byte.
Subscribes
    clock ticks of its phase (SENSE, stepped).
Publishes
    on the tick of step ``n``: the recorded ``sensor/<kind>``, ``user/profile``,
    injected ``stimulus/<name>`` and injected ``feedback`` of step ``n``, in recorded
    order, on their keys under this robot's prefix; then it acknowledges.
State
    The plan (step -> inputs), read from the recording at start.
Failure
    A recording that cannot be read is a ConfigError on start (the child exits 2).
"""

from __future__ import annotations

from dataclasses import dataclass

import zenoh
from pydantic import BaseModel, ConfigDict

from minibus.errors import ConfigError, UserError
from minibus.record.recording import open_recording
from minibus.record.replay import REPLAY_PHASE, plan_inputs
from minibus.bus.schemas import Tick
from minibus.service import Service


@dataclass(frozen=True)
class ReplaySettings:
    """What the replay takes from the robot spec: the devices whose touches are feedback."""

    feedback_devices: tuple[str, ...]


class ReplayParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    file: str


class ReplayInputs(Service):
    Params = ReplayParams
    Settings = ReplaySettings
    spec_role = "inputs"  # publishes every device's recorded readings (the robot spec's check)
    stepped = True
    phase = REPLAY_PHASE

    @classmethod
    def narrow(cls, spec, params) -> "ReplaySettings":
        return ReplaySettings(feedback_devices=tuple(spec.feedback_devices))

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.plan: dict[int, list[tuple[str, bytes]]] = {}
        self._pubs: dict[str, zenoh.Publisher] = {}
        self.published = 0

    async def on_start(self) -> None:
        try:
            self.plan = plan_inputs(open_recording(self.params.file).messages(), list(self.settings.feedback_devices))
        except UserError as exc:
            raise ConfigError(f"replay: {exc}") from None
        self.log.info("replay_plan", steps=len(self.plan), inputs=sum(map(len, self.plan.values())))

    def on_tick(self, tick: Tick) -> None:
        for rel, data in self.plan.pop(tick.step, []):
            key = f"{self.keys.prefix}/{rel}"
            pub = self._pubs.get(key)
            if pub is None:
                pub = self._pubs[key] = self.bus.session.declare_publisher(
                    key, congestion_control=zenoh.CongestionControl.BLOCK)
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
