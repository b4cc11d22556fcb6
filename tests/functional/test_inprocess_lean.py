"""The one-process step, lean (issue 11): few loop iterations a step, no fsync into a
temporary state directory (a real one keeps its durability), and sensors whose adapter
is async still publish and acknowledge on their tick.

Counts, not timings: how many turns of the asyncio loop and how many ``fsync`` calls a
run makes (each run is a few hundred steps of ``minibus.run.inprocess.simulate``).
"""

import asyncio
import os

from hardware_adapters.mock.rfid import MockRfid
from minibus.bus.schemas import RfidReading, Tick, TickAck
from minibus.run.inprocess import simulate
from minibus.service import Phase
from minibus.testing import ServiceHarness, wait_until
from services.sensors import SensorService


def _loop_turns(monkeypatch, steps: int) -> int:
    """Turns of the event loop (``_run_once``) of one in-process run of ``steps`` steps, on
    asyncio's own loop (uvloop's turns are not Python methods to count; the hand-overs
    that make a turn are the same code on both)."""
    monkeypatch.setenv("MINIBUS_LOOP", "asyncio")
    turns = [0]
    original = asyncio.BaseEventLoop._run_once

    def counted(self):
        turns[0] += 1
        return original(self)

    monkeypatch.setattr(asyncio.BaseEventLoop, "_run_once", counted)
    try:
        simulate(steps, seed=0, log_level=None)  # logging is global: leave it to the other tests
    finally:
        monkeypatch.setattr(asyncio.BaseEventLoop, "_run_once", original)
    return turns[0]


def test_a_step_in_process_takes_less_than_one_turn_of_the_loop(monkeypatch):
    # before: ~11 turns a step (each hop of a phase's chain, and each sensor's async tick,
    # woke the loop); now a phase's chain is handed over in one turn, so the steps share turns
    short, long = _loop_turns(monkeypatch, 40), _loop_turns(monkeypatch, 340)
    assert short > 0, "no turn of the loop counted: the run was not on asyncio's loop"
    per_step = (long - short) / 300
    assert per_step < 1.0, f"{per_step:.2f} loop turns a step"


def _fsyncs(monkeypatch, **kw) -> int:
    calls = [0]
    real = os.fsync

    def counted(fd):
        calls[0] += 1
        return real(fd)

    monkeypatch.setattr(os, "fsync", counted)
    try:
        simulate(65, seed=0, log_level=None, **kw)  # checkpoints at steps 29 and 59, and on stop
    finally:
        monkeypatch.setattr(os, "fsync", real)
    return calls[0]


def test_checkpoints_into_a_temporary_state_dir_are_not_fsynced(monkeypatch):
    assert _fsyncs(monkeypatch) == 0


def test_checkpoints_into_a_real_state_dir_stay_durable(monkeypatch, tmp_path):
    assert _fsyncs(monkeypatch, state_dir=tmp_path) >= 6  # the file and its directory, three times
    assert (tmp_path / "dopamine.npz").is_file()


class AsyncRfid(MockRfid):
    """A mock rfid whose ``poll`` and ``inject`` must be awaited (an adapter that waits)."""

    async def poll(self, t):
        await asyncio.sleep(0)  # an awaitable poll
        return super().poll(t)

    async def inject(self, reading):
        await asyncio.sleep(0)  # an awaitable inject
        return super().inject(reading)


async def test_a_sensor_with_an_async_adapter_still_publishes_then_acknowledges(router):
    async with ServiceHarness(router) as h:
        readings = await h.record(h.keys.sensor("rfid"), RfidReading)
        acks = await h.record(h.keys.clock_ack("rfid"), TickAck)
        rfid = h.service(
            SensorService, "rfid", {"device": "rfid", "adapter": f"{__name__}:AsyncRfid"}, health_period=0.05
        )
        await h.start(rfid)
        h.tick(Tick(step=0, phase=Phase.SENSE, t=0.0, dt=1.0, mode="sim"))
        await acks.wait_for(1)
        h.publish(h.keys.mock("rfid"), RfidReading(tag="broccoli"))
        h.tick(Tick(step=1, phase=Phase.SENSE, t=1.0, dt=1.0, mode="sim"))
        await acks.wait_for(2)
        assert readings.messages == [RfidReading(tag="broccoli", t=1.0)]
        assert [a.step for a in acks.messages] == [0, 1]


async def test_a_local_message_with_known_names_is_shared_as_built_and_an_unknown_name_still_rejected(router):
    """Validation on publish checks only what the constructor could not (the names, against
    the vocabulary): a message whose names are known reaches every local subscriber as the
    object built; one with an unknown name is the reject it was, with the same reason."""
    from minibus.bus import Bus
    from minibus.bus.local import LocalHub
    from minibus.bus.schemas import Motivation, Vocabulary

    vocab = Vocabulary(actions=frozenset({"eat", "drink"}), processes=frozenset({"hunger"}))
    hub = LocalHub(router._router)
    buses = []
    try:
        for _ in range(3):
            bus = Bus(router._router, "mini", vocab)
            bus.hub, bus.publish_thread = hub, False
            await bus.start()
            buses.append(bus)
        pub, a, b = buses
        got_a, got_b = [], []
        a.subscribe("mini/mini/motivation", Motivation, got_a.append)
        b.subscribe("mini/mini/motivation", Motivation, got_b.append)
        good = Motivation(
            step=1, t=1.0, intensities={"eat": 2.5}, anticipation={"drink": 0.5}, deficits={"hunger": 40.0}
        )
        pub.publish("mini/mini/motivation", good)
        bad = Motivation(step=2, t=2.0, intensities={"cake": 1.0})
        pub.publish("mini/mini/motivation", bad)
        await wait_until(
            lambda: got_a and got_b and a.stats.rejected and b.stats.rejected,
            5,
            "the good one delivered, the bad one rejected by each bus",
        )
        assert got_a == [good] and got_a[0] is good and got_b[0] is good
        assert a.stats.rejected == 1 and b.stats.rejected == 1
        expected = a.validate("k", bad.model_dump_json().encode(), Motivation)
        assert expected is None and "unknown action 'cake'" in a.last_reason
    finally:
        for bus in buses:
            await bus.close()
        hub.close()


def test_names_checked_on_publish_are_those_the_vocabulary_checks_and_other_shapes_fall_back():
    from minibus.bus import schemas
    from minibus.bus.local import names_known, vocabulary_fields

    assert vocabulary_fields(schemas.Tick) == ()
    assert vocabulary_fields(schemas.Decision) == (("action", "actions"), ("previous", "actions"), ("wants", "actions"))
    assert ("deficits", "processes") in vocabulary_fields(schemas.HomeostasisState)

    class Nested(schemas.Message):  # names inside a list inside a dict: validated as JSON instead
        plans: dict[str, list[schemas.ActionName]]

    assert vocabulary_fields(Nested) is None
    vocab = schemas.Vocabulary(actions=frozenset({"eat"}))
    fields = vocabulary_fields(schemas.Decision)
    assert names_known(fields, schemas.Decision(step=0, t=0.0, action="eat", reason="r", intensity=1.0), vocab)
    assert not names_known(
        fields, schemas.Decision(step=0, t=0.0, action=None, previous="nap", reason="r", intensity=1.0), vocab
    )
    assert names_known(
        fields, schemas.Decision(step=0, t=0.0, action="nap", reason="r", intensity=1.0), schemas.Vocabulary()
    )  # an empty set checks nothing
