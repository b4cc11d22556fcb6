"""check_service passes every shipped service and fails a broken one on the check it breaks."""

from __future__ import annotations

import asyncio
import random
import time

import pytest

from minibus.bus.schemas import ActionCommand, Decision, Expression, Motivation, Tick
from minibus.config.imports import load_class
from minibus.config.spec import RobotSpec
from minibus.service import Service
from minibus.testing import ServiceCheckError, check_service
from minibus.testing.demo import Talker

SPEC = RobotSpec.load("config/robot.yaml")
ENTRIES = [e for e in SPEC.runtime.services if e.enabled]


def chained_inputs(entry):
    """What the services upstream of ``entry`` publish in each step, where its step ends on
    one of their messages (the arbiter on the step's motivation, an action on its decision)."""
    keys = SPEC.runtime.robot_id
    from minibus.bus.keys import Keys

    k = Keys(keys)
    model = SPEC.require_model()
    if entry.cls == "services.arbiter:ArbiterService":
        def motivation(step: int, tick: Tick | None):
            intensities = {a: 10.0 * (i + 1) + step for i, a in enumerate(model.action_names)}
            return [(k.motivation(), Motivation(step=step, t=float(step), intensities=intensities,
                                                candidates=list(model.action_names),
                                                deficits={d: 50.0 for d in model.deficit_names}))]
        return motivation
    if entry.cls == "services.actions:ActionService":
        action = entry.params["action"]

        def decision(step: int, tick: Tick | None):
            out = [(k.action_command(action), ActionCommand(action=action, command="start", step=step))] \
                if step == 1 else []
            return [*out, (k.decision(), Decision(step=step, t=float(step), action=action if step >= 1 else None,
                                                  wants=action))]
        return decision
    return None


@pytest.mark.parametrize("entry", ENTRIES, ids=[e.name for e in ENTRIES])
def test_every_shipped_service_passes_check_service(entry):
    cls = load_class(entry.cls, Service, "service class")
    report = check_service(cls, SPEC, name=entry.name, steps=4, seed=3, inputs=chained_inputs(entry))
    assert report.name == entry.name and len(report.steps) == 4
    if report.stepped:  # one acknowledgement per step, of that step
        acks = report.published(f"mini/{SPEC.runtime.robot_id}/clock/ack/{entry.name}")
        assert [p.msg.step for p in acks] == [0, 1, 2, 3]


def test_the_report_holds_what_the_service_published_step_by_step():
    report = check_service(Talker, None, {"word": "hi"}, name="talker", steps=3)
    assert report.stepped and report.phase == 0
    said = [(p.msg.name, p.msg.params["step"]) for p in report.published("mini/mini/expression")]
    assert said == [("hi", 0), ("hi", 1), ("hi", 2)]
    assert [[p.key.rsplit("/", 1)[-1] for p in step] for step in report.steps] == [["expression", "talker"]] * 3


def test_the_arbiter_decides_on_every_motivation_it_is_given():
    entry = next(e for e in ENTRIES if e.name == "arbiter")
    report = check_service(load_class(entry.cls, Service, "service class"), SPEC, name="arbiter", steps=3,
                           inputs=chained_inputs(entry))
    decisions = report.published("mini/mini/decision")
    assert [p.msg.step for p in decisions] == [0, 1, 2]


# -- broken services: each must fail the check it breaks ----------------------------------


class Base(Service):
    stepped = True

    def publications(self) -> list[str]:
        return [self.keys.expression()]

    def say(self, tick: Tick, t: float = 0.0) -> None:
        self.publish(self.keys.expression(), Expression(name="hello", source=self.name, t=t))


class Good(Base):
    def on_tick(self, tick: Tick) -> None:
        self.say(tick, float(self.rng().random()))  # seeded by the run: deterministic


class Undeclared(Base):
    def on_tick(self, tick: Tick) -> None:
        self.publish(self.keys.expression(), Expression(name="hello", source=self.name))
        self.publish(self.keys.actuator("leds"), Expression(name="sneaky", source=self.name))


class AcksTwice(Base):
    def on_tick(self, tick: Tick) -> None:
        self.say(tick)
        self.ack(tick.step)  # and the base class acknowledges again after on_tick


class NeverAcks(Base):
    ack_after_tick = False

    def on_tick(self, tick: Tick) -> None:
        self.say(tick)


class AcksWithoutBeingStepped(Base):
    stepped = False

    def on_tick(self, tick: Tick) -> None:
        self.publish_ack(tick.step)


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


@pytest.mark.parametrize("cls, check, seen", [
    (Undeclared, "declared", "mini/mini/actuator/leds"),
    (AcksTwice, "acks", "saw 2 acknowledgement(s)"),
    (NeverAcks, "acks", "saw 0 acknowledgement(s)"),
    (AcksWithoutBeingStepped, "acks", "not stepped acknowledged 1 time"),
    (FromRandom, "determinism", "run 1:"),
    (FromTime, "determinism", "run 2:"),
    (Invalid, "valid", "not a valid Expression: name"),
    (TickFails, "errors", "step 1: 1 handler or tick failure"),
    (StartFails, "start", "no device"),
    (LeavesATask, "stop", "leaked-poller"),
], ids=lambda v: v.__name__ if isinstance(v, type) else None)
def test_a_broken_service_fails_the_check_it_breaks(cls, check, seen):
    with pytest.raises(ServiceCheckError) as info:
        check_service(cls, steps=3)
    assert info.value.check == check, str(info.value)
    assert seen in str(info.value)
    assert isinstance(info.value, AssertionError)
