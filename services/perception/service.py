"""Perception manager service: raw sensor readings to stimuli, touch to signed feedback.

Purpose
    The paper's perception manager (§3.2.1): one uniform view of what the robot perceives.
Subscribes
    ``sensor/<device>`` of every device a process's stimulus is bound to (:mod:`minibus.config.spec`;
    latest, FIFO for gesture devices such as touch), ``sensor/touch`` (FIFO) for feedback,
    ``stimulus/*`` (FIFO: injected stimuli, source other than perception; at most
    ``trust.stimulus_rate`` a second per source, the rest rejected).
Publishes
    ``stimulus/<name>`` on each onset/offset, ``perception`` every step (phase PERCEIVE),
    ``feedback`` for each touch (caress positive, hit negative). In real time an onset is
    published as soon as the reading arrives, not only at the next step.
State
    The debounced state of every stimulus (:mod:`services.perception.logic`).
Failure
    Invalid readings are rejected by the bus layer and change nothing.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import partial

from minibus.bus import Policy
from minibus.config.devices import DeviceKind
from minibus.bus.schemas import Feedback, Perception, Stimulus, Tick, TouchReading
from minibus.service import Phase, Service, Sub
from minibus.bus.trust import RateLimiter
from services.perception.logic import Perception as PerceptionLogic
from services.perception.logic import PerceptionParams


@dataclass(frozen=True)
class PerceptionSettings:
    """What perception takes from the robot spec: each process's stimulus binding (in
    process order) and the devices it listens to (those its stimuli are bound to, then the
    gesture devices whose touches are the user's feedback)."""

    perceived: tuple  # of minibus.config.spec.Perceived
    devices: tuple[DeviceKind, ...]

    def perceives(self, device: str) -> bool:
        """Some stimulus is perceived by ``device``."""
        return any(p.device.name == device for p in self.perceived)


class PerceptionService(Service):
    Params = PerceptionParams
    Settings = PerceptionSettings
    stepped = True
    phase = Phase.PERCEIVE

    @classmethod
    def narrow(cls, spec, params: PerceptionParams) -> PerceptionSettings:
        devices = dict.fromkeys([*spec.sensed_devices, *spec.feedback_devices])  # + the user's touches
        return PerceptionSettings(perceived=tuple(spec.perceived.values()),
                                  devices=tuple(spec.registry.sensor(d) for d in devices))

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.logic = PerceptionLogic(self.params, self.settings.perceived)
        self.t = 0.0
        self.step = 0
        self.realtime = True
        self.seen: dict[str, int] = {}
        tr = self.trust
        self.injected = RateLimiter(tr.stimulus_rate, tr.stimulus_burst, tr.max_sources)

    def publications(self) -> list[str]:
        k = self.keys
        return [k.stimulus("*"), k.perception(), k.feedback()]

    def subscriptions(self) -> list[Sub]:
        k = self.keys
        subs = []
        for kind in self.settings.devices:
            device = kind.name
            if kind.sense == "gesture":
                subs.append(Sub(k.sensor(device), kind.reading, partial(self.on_touch, device), Policy.FIFO))
            else:
                subs.append(Sub(k.sensor(device), kind.reading, partial(self.on_reading, device), Policy.LATEST))
        return [*subs, Sub(k.stimulus("*"), Stimulus, self.on_stimulus, Policy.FIFO)]

    def on_reading(self, device: str, msg) -> None:
        self.logic.reading(device, msg)
        if self.realtime:
            self._events()

    def on_touch(self, device: str, msg: TouchReading) -> None:
        reward = self.logic.touch(device, msg)
        self.publish(self.keys.feedback(), Feedback(gesture=msg.gesture, reward=reward, user_id=msg.user_id,
                                                    t=self.t, step=self.step))
        if self.realtime and self.settings.perceives(device):
            self._events()

    def on_stimulus(self, msg: Stimulus) -> None:
        if msg.source != "perception":
            now = time.monotonic() if self.realtime else self.t
            if not self.injected.allow(msg.source, now):
                self.reject(self.keys.stimulus(msg.name), msg, f"source {msg.source!r} over "
                            f"{self.trust.stimulus_rate:g} stimuli/s")
                return
            self.logic.inject(msg.name, msg.present)
            if self.realtime:
                self._events(publish=False)

    def _events(self, publish: bool = True) -> dict[str, bool]:
        events, present = self.logic.step(self.t)
        for name, on in events:
            if on:
                self.seen[name] = self.seen.get(name, 0) + 1
            if publish:
                self.publish(self.keys.stimulus(name),
                             Stimulus(name=name, present=on, t=self.t, step=self.step, source="perception"))
        return present

    def on_tick(self, tick: Tick) -> None:
        self.t, self.step, self.realtime = tick.t, tick.step, tick.mode == "realtime"
        present = self._events()
        self.publish(self.keys.perception(), Perception(step=tick.step, t=tick.t, present=present,
                                                        user_id=self.logic.user_id))
