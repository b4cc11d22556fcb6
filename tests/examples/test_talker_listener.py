"""examples/talker_listener: on the memory bus the listener hears each step's Chat, and
`minibus up --sim --config examples/talker_listener/robot.yaml` runs both lock-stepped."""

from __future__ import annotations

import re

from examples.talker_listener import Chat, Listener, Talker
from minibus.config.runtime import read_yaml
from minibus.service import Phase
from minibus.testing import MemoryHub, build_service, check_service
from tests.examples.conftest import EXAMPLES

CONFIG = EXAMPLES / "talker_listener" / "robot.yaml"


async def test_the_listener_hears_what_the_talker_says():
    talker, listener = build_service(Talker, CONFIG), build_service(Listener, CONFIG)
    async with MemoryHub("chatty") as hub:
        await hub.start(talker)
        await hub.start(listener)
        for step in range(3):
            hub.tick(step, Phase.WORLD)
            await hub.settle()
    assert [(m.step, m.text) for m in listener.heard] == [(0, "hello"), (1, "hello"), (2, "hello")]
    assert hub.of(hub.keys.key("chat"), Chat) == listener.heard


def test_both_pass_check_service():
    report = check_service(Talker, CONFIG, steps=3)
    assert [Chat.model_validate_json(p.payload).step for p in report.published("mini/chatty/chat")] == [0, 1, 2]
    check_service(
        Listener,
        CONFIG,
        steps=3,
        inputs=lambda step, tick: [("mini/chatty/chat", Chat(step=step, t=float(step), text="hi"))],
    )


def test_minibus_up_sim_runs_the_example(minibus):
    config = minibus.config(read_yaml(CONFIG))
    res = minibus.run("up", "--sim", "--steps", "6", "--log-level", "info", "--config", str(config))
    assert res.returncode == 0, res.stderr[-3000:]
    heard = [line for line in res.stderr.splitlines() if re.search(r"\bheard\b", line) and "service=listener" in line]
    assert len(heard) == 6 and all("text=hello" in line for line in heard), res.stderr[-3000:]
    assert "step=5" in heard[-1] and "total=6" in heard[-1]
