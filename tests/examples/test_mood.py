"""examples/mood on the in-memory bus and through check_service: its step is the step's
decision, its mood follows the well-being, and it publishes only what it declares."""

from __future__ import annotations

import pytest

from examples.mood import Mood, MoodService
from minibus.bus.keys import Keys
from minibus.bus.schemas import Decision, HomeostasisState, TickAck
from minibus.config.spec import RobotSpec
from minibus.service import Phase
from minibus.testing import MemoryHub, build_service, check_service
from tests.examples.conftest import with_mood


@pytest.fixture(scope="module")
def spec() -> RobotSpec:
    return RobotSpec.from_mapping(with_mood())


def state(step: int, wellbeing: float) -> HomeostasisState:
    return HomeostasisState(step=step, t=float(step), deficits={}, wellbeing=wellbeing)


def decision(step: int, action: str | None = "eat", preview: bool = False) -> Decision:
    return Decision(step=step, t=float(step), action=action, reason="test", preview=preview)


def test_it_is_configured_from_its_entry_and_works_in_phase_value(spec):
    mood = build_service(MoodService, spec)
    assert mood.name == "mood" and mood.config.gain == 1.0
    assert mood.phase == Phase.VALUE and mood.stepped
    assert mood.keys.key("mood") == "mini/mini/mood" and mood.keys.key("mood") in mood.topics().publishes


async def test_the_steps_decision_says_the_mood_and_ends_its_step(spec):
    mood = build_service(MoodService, spec)
    async with MemoryHub(spec.runtime.robot_id, spec.vocabulary) as hub:
        await hub.start(mood)
        hub.tick(0, Phase.VALUE)
        hub.publish(hub.keys.homeostasis_state(), state(0, 75.0))
        hub.publish(hub.keys.decision(), decision(0, preview=True))  # between steps: no mood
        await hub.settle()
        assert hub.of(hub.keys.key("mood"), Mood) == [] and hub.of(hub.keys.clock_ack("mood"), TickAck) == []
        hub.publish(hub.keys.decision(), decision(0))
        await hub.settle()
    (said,) = hub.of(hub.keys.key("mood"), Mood)
    assert (said.step, said.action, said.valence) == (0, "eat", 0.5)
    (ack,) = hub.of(hub.keys.clock_ack("mood"), TickAck)
    assert (ack.step, ack.phase) == (0, Phase.VALUE)


def test_it_passes_check_service(spec):
    keys = Keys(spec.runtime.robot_id)

    def inputs(step, tick):  # what homeostasis and the arbiter say in each step
        return [
            (keys.homeostasis_state(), state(step, 20.0 + 10 * step)),
            (keys.decision(), decision(step, "eat" if step % 2 else None)),
        ]

    report = check_service(MoodService, spec, steps=4, seed=1, inputs=inputs)
    moods = [Mood.model_validate_json(p.payload) for p in report.published(keys.key("mood"))]
    assert [m.step for m in moods] == [0, 1, 2, 3]
    assert [m.valence for m in moods] == pytest.approx([-0.6, -0.4, -0.2, 0.0])
    assert [m.action for m in moods] == [None, "eat", None, "eat"]


def test_minibus_up_records_it_and_echo_decodes_it(minibus):
    """The guide's "See it": a recording has the ``mood`` channel with Mood's JSON schema,
    and ``minibus echo mood`` decodes it from a robot running in real time."""
    import json

    from mcap.reader import make_reader

    config = str(minibus.config(with_mood()))
    out = minibus.cwd / "run.mcap"
    res = minibus.run(
        "up", "--sim", "--steps", "8", "--seed", "3", "--record", str(out), "--config", config, timeout=300
    )
    assert res.returncode == 0, res.stderr[-3000:]
    info = json.loads(minibus.run("info", str(out), "--json").stdout)
    topics = {t["key"]: (t["schema"], t["count"]) for t in info["topics"]}
    assert topics["mini/mini/mood"] == ("Mood", 8), topics
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    (chan,) = [c for c in summary.channels.values() if c.topic == "mini/mini/mood"]
    schema = summary.schemas[chan.schema_id]
    assert schema.encoding == "jsonschema" and json.loads(schema.data) == Mood.model_json_schema()

    minibus.up("--tick", "0.2", "--state", str(minibus.cwd / "state"), "--config", config)
    res = minibus.run("echo", "mood", "--json", "--count", "2", "--timeout", "90", "--config", config, timeout=120)
    assert res.returncode == 0, res.stderr[-3000:]
    lines = [json.loads(line) for line in res.stdout.splitlines() if line.startswith("{")]
    assert [line["key"] for line in lines] == ["mini/mini/mood"] * 2
    moods = [Mood.model_validate({k: v for k, v in line.items() if k != "key"}) for line in lines]
    assert all(-1.0 <= m.valence <= 1.0 for m in moods) and moods[1].step > moods[0].step
