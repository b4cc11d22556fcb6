"""The one-process step, lean (issue 11): few loop iterations a step, no fsync into a
temporary state directory (a real one keeps its durability), and sensors whose adapter
is async still publish and acknowledge on their tick.

Counts, not timings: how many turns of the asyncio loop and how many ``fsync`` calls a
run makes (each run is a few hundred steps of ``minibus.inprocess.simulate``).
"""

import asyncio
import os

from minibus.inprocess import simulate
from minibus.schemas import RfidReading, Tick, TickAck
from minibus.service import Phase
from minibus.testing import ServiceHarness
from hardware_adapters.mock.rfid import MockRfid
from services.sensors import SensorService


def _loop_turns(monkeypatch, steps: int) -> int:
    """Turns of the event loop (``_run_once``) of one in-process run of ``steps`` steps."""
    turns = [0]
    original = asyncio.BaseEventLoop._run_once

    def counted(self):
        turns[0] += 1
        return original(self)

    monkeypatch.setattr(asyncio.BaseEventLoop, "_run_once", counted)
    try:
        simulate(steps, seed=0)
    finally:
        monkeypatch.setattr(asyncio.BaseEventLoop, "_run_once", original)
    return turns[0]


def test_a_step_in_process_takes_less_than_one_turn_of_the_loop(monkeypatch):
    # before: ~11 turns a step (each hop of a phase's chain, and each sensor's async tick,
    # woke the loop); now a phase's chain is handed over in one turn, so the steps share turns
    short, long = _loop_turns(monkeypatch, 40), _loop_turns(monkeypatch, 340)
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
        simulate(65, seed=0, **kw)  # checkpoints at steps 29 and 59, and on stop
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
        await asyncio.sleep(0)
        return super().poll(t)

    async def inject(self, reading):
        await asyncio.sleep(0)
        return super().inject(reading)


async def test_a_sensor_with_an_async_adapter_still_publishes_then_acknowledges(router):
    async with ServiceHarness(router) as h:
        readings = await h.record(h.keys.sensor("rfid"), RfidReading)
        acks = await h.record(h.keys.clock_ack("rfid"), TickAck)
        rfid = SensorService(h.context("rfid", {"device": "rfid", "adapter": f"{__name__}:AsyncRfid"},
                                       health_period=0.05))
        await h.start(rfid)
        h.tick(Tick(step=0, phase=Phase.SENSE, t=0.0, dt=1.0, mode="sim"))
        await acks.wait_for(1)
        h.publish(h.keys.mock("rfid"), RfidReading(tag="broccoli"))
        h.tick(Tick(step=1, phase=Phase.SENSE, t=1.0, dt=1.0, mode="sim"))
        await acks.wait_for(2)
        assert readings.messages == [RfidReading(tag="broccoli", t=1.0)]
        assert [a.step for a in acks.messages] == [0, 1]
