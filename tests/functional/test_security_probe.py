"""On a secured robot (mutual TLS and the generated ACL) a service's probe is answered, so
its puts stay direct past the first budget (minibus.bus: direct puts)."""

from __future__ import annotations

import asyncio

from minibus.bus.schemas import Perception
from minibus.bus.sender import DIRECT_BUDGET
from minibus.testing import Recorder, Router
from tests.functional.test_security import VOCAB, K, _bus


async def test_a_secured_services_probes_are_answered_and_its_puts_stay_direct(security_dir):
    async with Router(security=security_dir, vocabulary=VOCAB) as router:
        perception, dopamine = await _bus(router, "perception"), await _bus(router, "dopamine")
        got = await Recorder(dopamine, K.perception(), Perception).start()
        msg = Perception(step=1, t=1.0, present={"water": True})
        n = 4 * DIRECT_BUDGET // len(msg.model_dump_json())  # four budgets' worth
        for i in range(n):
            perception.publish(K.perception(), Perception(step=i, t=float(i), present={"water": True}))
            if i % 20 == 0:
                await asyncio.sleep(0.005)  # the router answers meanwhile
        await got.wait_for(n, timeout=10)
        sender = perception._sender
        assert sender._read > 0, "no probe was answered"  # the ACL lets it through
        assert sender.probes >= 2 and sender.direct > n // 2, (sender.probes, sender.direct, sender.queued)
