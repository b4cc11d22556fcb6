"""check_service passes every shipped service and fails a broken one on the check it breaks."""

from __future__ import annotations

import asyncio
import random
import time

import pytest
from pydantic import Field

from minibus.bus.keys import Keys
from minibus.bus.schemas import Expression, LightReading, Message, Motivation, Tick, TickAck
from minibus.config.imports import load_class
from minibus.config.spec import RobotSpec
from minibus.service import Phase, Pub, QoS, Service, Sub
from minibus.testing import ServiceCheckError, check_service, recorded_inputs
from minibus.testing.demo import Talker

SPEC = RobotSpec.load("config/robot.yaml")
ENTRIES = [e for e in SPEC.runtime.services if e.enabled]


GOLDEN = "tests/golden/sim-30.mcap"


@pytest.mark.parametrize("entry", ENTRIES, ids=[e.name for e in ENTRIES])
def test_every_shipped_service_passes_check_service_on_the_golden_recordings_inputs(entry):
    cls = load_class(entry.cls, Service, "service class")
    inputs = recorded_inputs(GOLDEN, cls, SPEC, name=entry.name)
    report = check_service(cls, SPEC, name=entry.name, steps=30, seed=1, inputs=inputs)
    assert report.name == entry.name and len(report.steps) == 30
    acks = report.published(f"mini/mini/clock/ack/{entry.name}")
    assert [p.msg.step for p in acks] == (list(range(30)) if report.stepped else [])
    # what a valid run published is plausible to its subscribers, and nothing overflows
    assert (report.stats.rejected, report.stats.dropped, report.stats.errors) == (0, 0, 0)
    assert report.stats.msgs_in >= sum(len(rows) for rows in inputs[:30])  # its own echoes besides


def test_every_shipped_service_passes_check_service_on_ticks_alone_but_those_a_message_ends():
    waits = {"services.arbiter:ArbiterService", "services.actions:ActionService"}  # on motivation, decision
    for entry in ENTRIES:
        cls = load_class(entry.cls, Service, "service class")
        if entry.cls in waits:
            with pytest.raises(ServiceCheckError, match="saw 0 acknowledgement"):
                check_service(cls, SPEC, name=entry.name, steps=2)
        else:
            check_service(cls, SPEC, name=entry.name, steps=2)


def test_recorded_inputs_are_what_the_service_hears_in_recorded_order_with_its_tick():
    from services.arbiter import ArbiterService

    steps = recorded_inputs(GOLDEN, ArbiterService, SPEC)
    assert len(steps) == 30
    for step, rows in enumerate(steps):
        keys = [key.split("/", 2)[2] for key, _ in rows]
        assert keys[:2] == ["clock/tick/4", "motivation"], (step, keys)  # then its actions' statuses
        assert set(keys[2:]) <= {
            "action/sleep/status",
            "action/eat/status",
            "action/drink/status",
            "action/play/status",
        }
        assert rows[0][1].step == step and rows[1][1].step == step


def test_each_run_keeps_its_state_in_a_directory_of_its_own(tmp_path):
    from services.dopamine import DopamineService

    check_service(DopamineService, SPEC, steps=3, state_dir=tmp_path)  # the second run does not resume the first
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.npz")) == [
        "run-1/dopamine.npz",
        "run-2/dopamine.npz",
    ]


def test_a_service_that_cannot_be_built_fails_the_build_check():
    from services.homeostasis import HomeostasisService

    with pytest.raises(ServiceCheckError, match="processes") as info:
        check_service(HomeostasisService)  # an empty config: no processes to keep
    assert info.value.check == "build"


def test_the_report_holds_what_the_service_published_step_by_step():
    report = check_service(Talker, None, {"word": "hi"}, name="talker", steps=3)
    assert report.stepped and report.phase == 0
    said = [(p.msg.name, p.msg.params["step"]) for p in report.published("mini/mini/expression")]
    assert said == [("hi", 0), ("hi", 1), ("hi", 2)]
    assert [[p.key.rsplit("/", 1)[-1] for p in step] for step in report.steps] == [["expression", "talker"]] * 3


def test_inputs_that_hold_the_tick_are_sent_around_it_others_after_it():
    from services.perception import PerceptionService

    k = Keys("mini")
    dark = (k.sensor("photosensor"), LightReading(level=0.05))
    tick = (k.clock_tick(PerceptionService.phase), None)  # where the tick goes; check_service makes it

    def onsets(inputs) -> list[int]:
        report = check_service(PerceptionService, SPEC, steps=3, inputs=inputs)
        return [p.msg.step for p in report.published(k.stimulus("lights_off")) if p.msg.present]

    assert onsets([[], [dark, tick], []]) == [1]  # the reading comes before the step's tick
    assert onsets([[], [dark], []]) == [2]  # after it: perceived at the next step


def test_the_arbiter_decides_on_every_motivation_it_is_given():
    from services.arbiter import ArbiterService

    model = SPEC.require_model()
    k = Keys("mini")

    def motivation(step: int, tick: Tick | None):
        intensities = {a: 10.0 * (i + 1) + step for i, a in enumerate(model.action_names)}
        return [
            (
                k.motivation(),
                Motivation(
                    step=step,
                    t=float(step),
                    intensities=intensities,
                    candidates=list(model.action_names),
                    deficits={d: 50.0 for d in model.deficit_names},
                ),
            )
        ]

    report = check_service(ArbiterService, SPEC, steps=3, inputs=motivation)
    decisions = [p.msg for p in report.published(k.decision())]
    assert [d.step for d in decisions] == [0, 1, 2]
    assert all(d.action in model.action_names for d in decisions)


# -- broken services: each must fail the check it breaks ----------------------------------


class Base(Service):
    phase = Phase.WORLD  # ticked and waited for: stepped

    def publications(self) -> list[Pub]:
        return [Pub(self.keys.expression(), Expression)]

    def say(self, tick: Tick, t: float = 0.0) -> None:
        self.publish(self.keys.expression(), Expression(name="hello", source=self.name, t=t))


class Ready(Message):
    """What ends a chained service's step (``QoS.STEP``), as a motivation ends the arbiter's."""

    step: int = Field(ge=0)


class Chained(Base):
    """Its step ends on a ``Ready`` of the step (``QoS.STEP``) on each of ``ends``, which it
    publishes itself on ``sends`` after its tick (its own messages come back to it)."""

    ends: tuple[str, ...] = ("ready",)
    sends: tuple[str, ...] = ("ready",)

    def subscriptions(self) -> list[Sub]:
        return [Sub(self.keys.key(k), Ready, self.on_ready, QoS.STEP) for k in self.ends]

    def publications(self) -> list[Pub]:
        return [*super().publications(), *(Pub(self.keys.key(k), Ready) for k in self.sends)]

    def on_ready(self, msg: Ready) -> None:
        pass

    def on_tick(self, tick: Tick) -> None:
        self.say(tick)
        for k in self.sends:
            self.publish(self.keys.key(k), Ready(step=tick.step))


class Good(Base):
    def on_tick(self, tick: Tick) -> None:
        self.say(tick, float(self.rng().random()))  # seeded by the run: deterministic


class Undeclared(Base):
    def on_tick(self, tick: Tick) -> None:
        self.publish(self.keys.expression(), Expression(name="hello", source=self.name))
        self.publish(self.keys.actuator("leds"), Expression(name="sneaky", source=self.name))


class HearsUndeclared(Base):
    async def on_start(self) -> None:
        self.bus.subscribe(self.keys.decision(), Expression, lambda msg: None)  # not in subscriptions()

    def on_tick(self, tick: Tick) -> None:
        self.say(tick)


class AcksTwice(Chained):
    """A service cannot acknowledge by hand in this API; what acknowledges a step twice is
    a step that two messages end: two ``QoS.STEP`` subscriptions, both sent once in each
    step (the second is taken for a re-sent step, and acknowledged again, though no
    message came twice: a genuine double acknowledgement, unlike :class:`Repeated`'s)."""

    ends = sends = ("ready/a", "ready/b")


class NeverAcks(Chained):
    """Its step ends on a message nobody sends: the tick alone never ends it."""

    sends = ()


class AcksWithoutBeingStepped(Chained):
    """Ticked in EXPRESS (never waited for), yet its step ends on a message (``QoS.STEP``):
    it acknowledges steps the clock does not wait for."""

    phase = Phase.EXPRESS


class FromRandom(Base):
    def on_tick(self, tick: Tick) -> None:
        self.say(tick, random.random())


class FromTime(Base):
    def on_tick(self, tick: Tick) -> None:
        self.say(tick, time.time())


class Invalid(Base):
    def on_tick(self, tick: Tick) -> None:
        self.publish(self.keys.expression(), Expression.model_construct(name="Not A Name", source=self.name))


class TickFails(Base):
    def on_tick(self, tick: Tick) -> None:
        if tick.step == 1:
            raise RuntimeError("boom")
        self.say(tick)


class StartFails(Base):
    async def on_start(self) -> None:
        raise RuntimeError("no device")

    def on_tick(self, tick: Tick) -> None:
        self.say(tick)


class LeavesATask(Base):
    async def on_start(self) -> None:
        self.forever = asyncio.get_running_loop().create_task(asyncio.Event().wait(), name="leaked-poller")

    def on_tick(self, tick: Tick) -> None:
        self.say(tick)


def test_a_correct_service_passes():
    report = check_service(Good, steps=3)
    assert len(report.published("mini/mini/expression")) == 3


@pytest.mark.parametrize(
    "cls, check, seen",
    [
        (Undeclared, "declared", "mini/mini/actuator/leds"),
        (HearsUndeclared, "declared", "subscribes mini/mini/decision"),
        (AcksTwice, "acks", "saw 2 acknowledgement(s)"),
        (NeverAcks, "acks", "saw 0 acknowledgement(s)"),
        (AcksWithoutBeingStepped, "acks", "not stepped acknowledged 1 time"),
        (FromRandom, "determinism", "run 1:"),
        (FromTime, "determinism", "run 2:"),
        (Invalid, "valid", "not a valid Expression: name"),
        (TickFails, "errors", "step 1: 1 handler or tick failure"),
        (StartFails, "start", "no device"),
        (LeavesATask, "stop", "leaked-poller"),
    ],
    ids=lambda v: v.__name__ if isinstance(v, type) else None,
)
def test_a_broken_service_fails_the_check_it_breaks(cls, check, seen):
    with pytest.raises(ServiceCheckError) as info:
        check_service(cls, steps=3)
    assert info.value.check == check, str(info.value)
    assert seen in str(info.value)
    assert isinstance(info.value, AssertionError)


async def test_from_a_coroutine_check_service_says_to_await_check_service_async():
    from minibus.testing import check_service_async

    with pytest.raises(RuntimeError, match="await check_service_async"):
        check_service(Good, steps=1)
    report = await check_service_async(Good, steps=2)
    assert [p.msg.t for p in report.published("mini/mini/expression")] == [report.steps[0][0].msg.t] * 2


def test_how_the_clock_drives_a_service_is_read_from_its_class():
    from minibus.testing.build import build_service, is_stepped, tick_phase
    from services.actuators import ActuatorService
    from services.expression import ExpressionManager

    drives = {
        name: (tick_phase(s), is_stepped(s))
        for name, s in [
            ("talker", build_service(Talker, name="talker")),
            ("leds", build_service(ActuatorService, SPEC, name="leds")),
            ("expression", build_service(ExpressionManager, SPEC)),
        ]
    }
    assert drives == {"talker": (0, True), "leds": (None, False), "expression": (7, False)}

    class PhaseOnly:  # no context with a `stepped:` override: its phase alone says
        def __init__(self, phase):
            self.phase = phase

    assert (tick_phase(PhaseOnly(None)), is_stepped(PhaseOnly(None))) == (None, False)
    assert (tick_phase(PhaseOnly(4)), is_stepped(PhaseOnly(4))) == (4, True)


# -- what the reviewer found ---------------------------------------------------------------


class AcksForAnother(Base):
    """Declares and publishes the arbiter's acknowledgement: a forged ack of another service."""

    def publications(self) -> list[Pub]:
        return [*super().publications(), Pub(self.keys.clock_ack("arbiter"), TickAck)]

    def on_tick(self, tick: Tick) -> None:
        self.say(tick)
        self.publish(self.keys.clock_ack("arbiter"), TickAck(service="arbiter", step=tick.step, phase=tick.phase))


class AcksInAnothersName(Base):
    """Publishes on its own acknowledgement key a TickAck that names another service."""

    def on_tick(self, tick: Tick) -> None:
        self.say(tick)
        self.publish(self.keys.clock_ack(self.name), TickAck(service="arbiter", step=tick.step, phase=tick.phase))


class Ticks(Base):
    """Declares and publishes the clock's ticks of another phase."""

    def publications(self) -> list[Pub]:
        return [*super().publications(), Pub(self.keys.clock_tick(9), Tick)]

    def on_tick(self, tick: Tick) -> None:
        self.say(tick)
        self.publish(self.keys.clock_tick(9), Tick(step=tick.step, phase=9, t=tick.t, dt=tick.dt, mode="sim"))


@pytest.mark.parametrize("cls", [AcksForAnother, AcksInAnothersName, Ticks], ids=lambda c: c.__name__)
def test_a_service_that_publishes_on_anothers_framework_key_fails(cls):
    with pytest.raises(ServiceCheckError) as info:
        check_service(cls, steps=2)
    assert info.value.check in ("declared", "acks"), str(info.value)


class Repeated(Chained):
    """Its step ends on a ``Ready`` another service sends, twice in each step (as the
    arbiter re-sends its decision when the clock re-sends a tick)."""

    sends = ()


def test_a_step_message_that_arrives_twice_may_be_acknowledged_twice():
    ready = Keys("mini").key("ready")
    report = check_service(Repeated, steps=3, inputs=lambda step, tick: [(ready, Ready(step=step))] * 2)
    assert [p.msg.step for p in report.published("mini/mini/clock/ack/repeated")] == [0, 0, 1, 1, 2, 2]


class Blocks(Base):
    def on_tick(self, tick: Tick) -> None:
        time.sleep(1.5)  # blocks the event loop: every other service waits
        self.say(tick)


def test_a_tick_that_blocks_the_event_loop_longer_than_the_timeout_fails():
    started = time.monotonic()
    with pytest.raises(ServiceCheckError) as info:
        check_service(Blocks, steps=3, timeout=0.5)
    assert info.value.check == "blocking", str(info.value)
    assert "step 0" in str(info.value)
    assert time.monotonic() - started < 5.0  # the first blocked step fails it
