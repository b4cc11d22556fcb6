"""docs/services.md's example service runs as written: configured, ticked in its phase,
publishing what it declares, built from a robot config's entry."""

from __future__ import annotations

import re
import types

from minibus.config.paths import REPO_ROOT
from minibus.bus.schemas import Decision, Expression, Tick
from minibus.service import Phase
from minibus.testing import ServiceHarness, service

DOC = (REPO_ROOT / "docs" / "services.md").read_text(encoding="utf-8")


def example() -> types.ModuleType:
    """The first Python block of the guide, as a module."""
    code = re.search(r"```python\n(.*?)```", DOC, re.S).group(1)
    module = types.ModuleType("mood_example")
    exec(compile(code, "docs/services.md", "exec"), module.__dict__)
    return module


def test_the_example_declares_what_it_publishes_and_is_ticked_last():
    Mood = example().Mood
    mood = service(Mood, "mood", {"word": "glad"})
    assert mood.config.word == "glad" and mood.phase == Phase.EXPRESS and not mood.stepped
    assert mood.keys.expression() in mood.topics().publishes


async def test_the_example_says_its_word_on_its_tick(router):
    Mood = example().Mood
    async with ServiceHarness(router) as h:
        heard = await h.record(h.keys.expression(), Expression)
        mood = h.service(Mood, "mood", {"word": "glad"})
        await h.start(mood)
        h.publish(h.keys.decision(), Decision(step=0, t=0.0, action="eat", reason="test"))
        h.tick(Tick(step=0, phase=int(Phase.EXPRESS), t=0.0, dt=1.0, mode="sim"))
        (_, msg), = await heard.wait_for(1)
        assert msg.name == "glad" and msg.source == "mood"
