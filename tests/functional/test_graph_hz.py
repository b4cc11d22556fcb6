"""``minibus graph`` and ``minibus hz`` against real services on an in-process bus."""

from __future__ import annotations

import asyncio
import json

from minibus.bus.schemas import ServiceTopics
from minibus.cli.graph import survey
from minibus.cli.main import main
from minibus.config.runtime import default_config_path, read_yaml
from minibus.config.spec import vocabulary_of
from minibus.testing import ServiceHarness, alive_keys
from services.arbiter.service import ArbiterService
from services.homeostasis.service import HomeostasisService

RAW = read_yaml(default_config_path())
VOCAB = vocabulary_of(RAW)


async def test_services_answer_what_they_subscribe_and_publish(router):
    async with ServiceHarness(router, vocabulary=VOCAB) as h:
        await h.start(
            h.service(HomeostasisService, "homeostasis", config=RAW), h.service(ArbiterService, "arbiter", config=RAW)
        )
        ((key, t),) = await h.probe.query(h.keys.topics("arbiter"), ServiceTopics, timeout=5.0)
        assert key == h.keys.topics("arbiter") and t.cls == "services.arbiter.service:ArbiterService"
        assert {"motivation", "action/*/status", "clock/tick/4"} <= set(t.subscribes)
        assert {"decision", "action/*/command", "health/arbiter", "clock/ack/arbiter"} <= set(t.declared)
        # a liveliness get right after a token appeared can still miss it: ask until both show
        await alive_keys(h.probe, [h.keys.alive("arbiter"), h.keys.alive("homeostasis")], timeout=5.0)
        graph = await survey(h.probe, 5.0)
        services = {s["service"]: s for s in graph["services"]}
        assert services["homeostasis"]["alive"] and "homeostasis/state" in services["homeostasis"]["publishes"]
        topics = {row["key"]: row for row in graph["topics"]}
        # no service started here listens to the state
        assert topics["homeostasis/state"] == {
            "key": "homeostasis/state",
            "publishers": ["homeostasis"],
            "subscribers": [],
        }
        assert topics["decision"]["publishers"] == ["arbiter"]


async def test_hz_measures_count_and_sizes_of_what_travels(router, capsys):
    async with ServiceHarness(router, vocabulary=VOCAB) as h:
        argv = ["hz", "decision", "--connect", router.endpoint, "--count", "5", "--json", "--period", "5"]
        run = asyncio.ensure_future(asyncio.to_thread(main, argv))
        sent = 0
        while not run.done() and sent < 500:  # until hz has its five (it subscribes a moment after starting)
            h.publish_raw(h.keys.decision(), b"x" * 100)  # hz never decodes: any payload counts
            h.publish_raw(h.keys.motivation(), b"y" * 7)  # another key: not counted
            sent += 1
            await asyncio.sleep(0.02)  # the pace of the puts until hz has its five
        assert await run == 0
    final = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert final["final"] and final["key"] == "decision" and final["count"] >= 5 and final["keys"] == 1
    assert (final["size_min"], final["size_max"], final["bytes"]) == (100, 100, 100 * final["count"])
    assert 1 < final["rate"] < 1000 and final["period_min"] > 0
