"""``minibus view``'s service over a real in-process bus, watched by a real WebSocket client.

The client connects with foxglove-sdk's subprotocol, reads the advertised channels (their
JSON Schemas from the pydantic models), subscribes and decodes what the bus carried.
"""

from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

from minibus.bus.schemas import Dopamine, Health, HomeostasisState
from minibus.config.runtime import default_config_path, read_yaml
from minibus.config.spec import vocabulary_of
from minibus.observe.view import DEFAULT_TOPICS, FoxgloveView
from minibus.testing import ServiceHarness, free_port
from minibus.testing.wsclient import SUBPROTOCOL, FoxgloveClient

VOCAB = vocabulary_of(read_yaml(default_config_path()))


def dopamine(step: int, action: str = "eat", level: float = 1.25) -> Dopamine:
    return Dopamine(
        action=action, step=step, t=float(step), situation=["hunger"], dopamine=level, expected_reward=0.5, live=True
    )


async def test_view_serves_json_schema_channels_and_forwards_bus_messages(router):
    async with ServiceHarness(router, vocabulary=VOCAB) as h:
        view = h.service(FoxgloveView, "view", {"port": free_port()})
        await h.start(view)
        async with FoxgloveClient(f"ws://127.0.0.1:{view.port}") as fg:
            assert fg.subprotocol == SUBPROTOCOL
            expected = [f"/dopamine/{a}" for a in ("drink", "eat", "play", "sleep")]
            channels = await fg.wait_for_topics(
                [*expected, "/motivation", "/homeostasis/state", "/decision", "/expression"]
            )
            assert fg.server_info["op"] == "serverInfo"
            eat = channels["/dopamine/eat"]
            assert (eat["encoding"], eat["schemaEncoding"], eat["schemaName"]) == ("json", "jsonschema", "Dopamine")
            schema = json.loads(eat["schema"])
            assert schema["type"] == "object" and {"dopamine", "expected_reward", "step"} <= set(schema["properties"])
            assert json.loads(channels["/homeostasis/state"]["schema"])["properties"]["wellbeing"]["maximum"] == 100

            await fg.subscribe("/dopamine/eat", "/homeostasis/state")
            # the subscription reaches the server asynchronously: publish until one comes through
            got = None
            for step in range(50):
                h.publish(h.keys.dopamine("eat"), dopamine(step))
                h.publish(h.keys.dopamine("drink"), dopamine(step, "drink"))  # not subscribed: never forwarded
                try:
                    got = await fg.next_message(timeout=0.1)
                    break
                except TimeoutError:
                    continue
            assert got is not None, "no dopamine message reached the WebSocket client"
            topic, log_time, payload = got
            msg = Dopamine.model_validate_json(payload)
            assert topic == "/dopamine/eat" and msg.action == "eat" and msg.dopamine == 1.25 and log_time > 0

            h.publish(
                h.keys.homeostasis_state(), HomeostasisState(step=3, t=3.0, deficits={"hunger": 40.0}, wellbeing=72.5)
            )
            h.publish(h.keys.health("arbiter"), Health(service="arbiter", pid=1, host="h", started_at=0, uptime=1))
            topic, _, payload = await fg.next_message()
            assert topic == "/homeostasis/state" and HomeostasisState.model_validate_json(payload).wellbeing == 72.5
            # a key first seen on the bus becomes a channel of its own
            await fg.wait_for_topics(["/health/arbiter"])
        assert view.forwarded >= 2


async def test_view_port_in_use_is_a_one_line_error(router):
    async with ServiceHarness(router, vocabulary=VOCAB) as h:
        first = h.service(FoxgloveView, "view1", {"port": 0})
        await h.start(first)
        second = h.service(FoxgloveView, "view2", {"port": first.port})
        with pytest.raises(AssertionError, match="cannot serve Foxglove on 127.0.0.1:.*in use"):
            await h.start(second)


def test_view_params_reject_unknown_topics():
    with pytest.raises(ValidationError, match="unknown topic 'dopamin'"):
        FoxgloveView.Config.model_validate({"topics": ["dopamin"]})
    assert set(DEFAULT_TOPICS) == {"dopamine", "motivation", "homeostasis", "decision", "expression", "health"}
