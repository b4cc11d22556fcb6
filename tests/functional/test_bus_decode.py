"""Validation on every message, once per process: buses of one process share it."""

from __future__ import annotations

import asyncio

from minibus.bus import Bus
from minibus.bus.schemas import Stimulus, Vocabulary
from minibus.testing import Recorder

VOCAB = Vocabulary(stimuli=frozenset({"broccoli"}))


async def test_one_payload_is_validated_once_for_every_bus_of_the_process(router, monkeypatch):
    session = router.session()
    buses = [Bus(session, "mini", VOCAB) for _ in range(3)]  # three services of one process
    other = Bus(session, "mini", Vocabulary(stimuli=frozenset({"water"})))  # another vocabulary
    for bus in (*buses, other):
        await bus.start()
    try:
        key = buses[0].keys.stimulus("broccoli")
        recs = [await Recorder(bus, key, Stimulus).start() for bus in (*buses, other)]
        calls = []
        original = Stimulus.__pydantic_validator__

        class Counting:  # the bus calls the model's validator itself (model_validate_json's core)
            def validate_json(self, data, **kw):
                calls.append(data)
                return original.validate_json(data, **kw)

            def __getattr__(self, name):  # building a model validates in Python: not counted
                return getattr(original, name)

        monkeypatch.setattr(Stimulus, "__pydantic_validator__", Counting())
        sender = await router.bus(vocabulary=VOCAB)
        sender.publish(key, Stimulus(name="broccoli", present=True, step=1))
        sender.publish_raw(key, b'{"v": 1, "name": "broccoli", "present": "maybe"}')
        sender.publish(key, Stimulus(name="broccoli", present=False, step=2))
        for rec in recs[:3]:
            await rec.wait_for(2)
        await asyncio.sleep(0.05)  # nothing more comes: an absence is waited for with time
        assert [[m.step for m in rec.messages] for rec in recs[:3]] == [[1, 2]] * 3
        assert recs[3].messages == []  # "broccoli" is unknown to the other vocabulary: rejected there
        assert all(bus.stats.rejected == 1 for bus in buses)  # the garbage: rejected and counted on each
        assert other.stats.rejected == 3
        # each valid payload validated once for the three buses, once for the other vocabulary;
        # the garbage (never cached) once per bus
        assert len(calls) == 2 + 2 + 4, calls
        assert recs[0].messages[0] is recs[1].messages[0]  # immutable, so shared
    finally:
        for bus in (*buses, other):
            await bus.close()
