"""Perception manager service: raw sensor readings to stimuli, touch to signed feedback.

Purpose
    The paper's perception manager (§3.2.1): one uniform view of what the robot perceives.
Subscribes
    ``sensor/<device>`` of every device a process's stimulus is bound to
    (:mod:`minibus.config.spec`) and of the gesture devices whose touches are feedback
    (latest; FIFO for gesture devices), ``stimulus/*`` (FIFO: injected stimuli, rate-limited).
Publishes
    ``stimulus/<name>`` on each onset/offset, ``perception`` every step (phase PERCEIVE),
    ``feedback`` for each touch (caress positive, hit negative); see :class:`PerceptionService`.
State
    The debounced state of every stimulus (:mod:`services.perception.logic`).
Failure
    Invalid readings are rejected by the bus layer and change nothing."""

from __future__ import annotations

from functools import partial

from minibus.bus.schemas import Feedback, Perception, Stimulus, Tick, TouchReading
from minibus.config.devices import DeviceKind
from minibus.service import Phase, Pub, QoS, Service, ServiceConfig, Sub, derived
from services.perception.logic import Perception as PerceptionLogic
from services.perception.logic import PerceptionParams


class PerceptionConfig(PerceptionParams, ServiceConfig):
    #: each process's stimulus binding, in process order (minibus.config.spec.Perceived)
    perceived: tuple = derived((), "each process's stimulus binding")
    #: the devices it listens to: those its stimuli are bound to, then the gesture devices
    #: whose touches are the user's feedback
    devices: tuple[DeviceKind, ...] = derived((), "the devices it listens to")

    @classmethod
    def from_spec(cls, spec, params) -> PerceptionConfig:
        config = super().from_spec(spec, params)
        devices = dict.fromkeys([*spec.sensed_devices, *spec.feedback_devices])  # + the user's touches
        return config.model_copy(
            update={
                "perceived": tuple(spec.perceived.values()),
                "devices": tuple(spec.registry.sensor(d) for d in devices),
            }
        )

    def perceives(self, device: str) -> bool:
        """Some stimulus is perceived by ``device``."""
        return any(p.device.name == device for p in self.perceived)


class PerceptionService(Service):
    """Perceives the stimuli every step and turns touches into feedback.

    Injected stimuli (``stimulus/*`` of a source other than perception) enter the robot
    here: at most ``trust.stimulus_rate`` a second per source, the rest rejected. In real
    time an onset is published as soon as the reading arrives, not only at the next step.
    """

    Config = PerceptionConfig
    phase = Phase.PERCEIVE

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.logic = PerceptionLogic(self.config, self.config.perceived)
        self.seen: dict[str, int] = {}

    def publications(self) -> list[Pub]:
        k = self.keys
        return [Pub(k.stimulus("*"), Stimulus), Pub(k.perception(), Perception), Pub(k.feedback(), Feedback)]

    def subscriptions(self) -> list[Sub]:
        k = self.keys
        subs = []
        for kind in self.config.devices:
            device = kind.name
            if kind.sense == "gesture":
                subs.append(Sub(k.sensor(device), kind.reading, partial(self.on_touch, device), QoS.COMMANDS))
            else:
                subs.append(Sub(k.sensor(device), kind.reading, partial(self.on_reading, device), QoS.SENSOR))
        # injected stimuli enter the robot here: their one rate limit (perception's own are not limited)
        return [*subs, Sub(k.stimulus("*"), Stimulus, self.on_stimulus, QoS.COMMANDS.limited("stimulus"))]

    def on_reading(self, device: str, msg) -> None:
        self.logic.reading(device, msg)
        if not self.sim:
            self._events()

    def on_touch(self, device: str, msg: TouchReading) -> None:
        reward = self.logic.touch(device, msg)
        self.publish(
            self.keys.feedback(),
            Feedback(
                gesture=msg.gesture, reward=reward, user_id=msg.user_id, t=self.clock.t, step=max(0, self.clock.step)
            ),
        )
        if not self.sim and self.config.perceives(device):
            self._events()

    def on_stimulus(self, msg: Stimulus) -> None:
        if msg.source != "perception":
            self.logic.inject(msg.name, msg.present)
            if not self.sim:
                self._events(publish=False)

    def _events(self, publish: bool = True) -> dict[str, bool]:
        t, step = self.clock.t, max(0, self.clock.step)
        events, present = self.logic.step(t)
        for name, on in events:
            if on:
                self.seen[name] = self.seen.get(name, 0) + 1
            if publish:
                self.publish(
                    self.keys.stimulus(name), Stimulus(name=name, present=on, t=t, step=step, source="perception")
                )
        return present

    def on_tick(self, tick: Tick) -> None:
        present = self._events()
        self.publish(
            self.keys.perception(), Perception(step=tick.step, t=tick.t, present=present, user_id=self.logic.user_id)
        )
