"""Message schemas: what each family accepts and what it rejects at the edge."""

import json
import math

import pytest
from pydantic import ValidationError

from minibus.bus import schemas as s
from minibus.bus.schemas import SCHEMA_VERSION, Vocabulary
from minibus.config.runtime import REPO_ROOT, read_yaml
from minibus.observe.catalog import catalog_of

ROBOT = read_yaml(REPO_ROOT / "config" / "robot.yaml")
ROBOT_MOOD = {**ROBOT, "services": [*ROBOT["services"], {"name": "mood", "class": "tests.fixtures.mood:MoodService"}]}

VOCAB = Vocabulary(
    stimuli=frozenset({"broccoli", "water", "user"}),
    actions=frozenset({"eat", "drink", "play", "sleep"}),
    processes=frozenset({"hunger", "thirst", "boredom", "fatigue"}),
)
CTX = VOCAB.context()

# One valid payload per message family (as JSON-ready dicts).
VALID = {
    s.LightReading: {"level": 0.4, "t": 1.5},
    s.RfidReading: {"tag": "broccoli"},
    s.CameraReading: {"user_present": True, "user_id": "ana"},
    s.TouchReading: {"gesture": "caress", "intensity": 3.0},
    s.Stimulus: {"name": "broccoli", "present": True, "step": 4},
    s.Perception: {"step": 1, "t": 1.0, "present": {"broccoli": True, "water": False}},
    s.Feedback: {"gesture": "hit", "reward": -0.5},
    s.HomeostasisState: {
        "step": 2,
        "t": 2.0,
        "deficits": {"hunger": 40.0, "thirst": 0.0},
        "wellbeing": 80.0,
        "active": ["hunger"],
        "reductions": {"hunger": 2.0},
        "action": "eat",
    },
    s.Tick: {"step": 0, "t": 0.0, "dt": 1.0, "mode": "sim"},
    s.TickAck: {"service": "dopamine", "step": 0},
    s.Dopamine: {"action": "eat", "step": 3, "t": 3.0, "dopamine": 0.2, "expected_reward": 0.1},
    s.Motivation: {"step": 3, "t": 3.0, "intensities": {"eat": 0.7, "play": 0.1}},
    s.Decision: {"step": 3, "t": 3.0, "action": "eat", "previous": None, "reason": "hungry"},
    s.ActionCommand: {"action": "eat", "command": "start"},
    s.ActionStatus: {"action": "eat", "state": "running", "effect": {"hunger": 2.5}},
    s.Expression: {"name": "blink", "source": "idle_motion", "priority": 10, "params": {"n": 2}},
    s.ActuatorCommand: {"kind": "leds", "command": "color", "params": {"rgb": "ff0000"}},
    s.UserProfile: {"user_id": "ana", "beta": {"broccoli": 1.5}},
    s.Health: {"service": "clock", "pid": 12, "host": "mini", "started_at": 1.0, "uptime": 0.5},
    s.ServiceTopics: {
        "service": "arbiter",
        "cls": "services.arbiter:ArbiterService",
        "subscribes": ["motivation"],
        "declared": ["decision", "action/*/command"],
        "published": ["decision"],
    },
    s.SupervisorStatus: {
        "supervisor": "supervisor_12",
        "host": "mini",
        "state": "degraded",
        "groups": {"devices": {"state": "failed", "services": ["rfid"], "restarts": 5}},
    },
}

# (model, field, bad value): a wrong type or an out-of-range value per family.
INVALID = [
    (s.LightReading, "level", 1.5),
    (s.LightReading, "level", "bright"),
    (s.LightReading, "t", -1.0),
    (s.RfidReading, "tag", "a/b"),
    (s.CameraReading, "user_present", "maybe"),
    (s.TouchReading, "gesture", "poke"),
    (s.TouchReading, "intensity", 0.0),
    (s.Stimulus, "name", "Broccoli"),
    (s.Stimulus, "present", [True]),
    (s.Stimulus, "step", -1),
    (s.Perception, "present", {"broccoli": "perhaps"}),
    (s.Feedback, "reward", "a lot"),
    (s.HomeostasisState, "deficits", {"hunger": 100.5}),
    (s.HomeostasisState, "deficits", {"hunger": -0.1}),
    (s.HomeostasisState, "wellbeing", 101.0),
    (s.Tick, "dt", 0.0),
    (s.Tick, "mode", "fast"),
    (s.TickAck, "step", 1.5),
    (s.Dopamine, "dopamine", None),
    (s.Motivation, "intensities", {"eat": "high"}),
    (s.Decision, "reason", "x" * 201),
    (s.ActionCommand, "command", "explode"),
    (s.ActionStatus, "state", "dancing"),
    (s.Expression, "priority", 101),
    (s.Expression, "duration", 0),
    (s.ActuatorCommand, "command", "c" * 65),
    (s.Tick, "phase", 100),
    (s.TickAck, "phase", -1),
    (s.HomeostasisState, "reductions", {"hunger": 101.0}),
    (s.UserProfile, "beta", {"broccoli": 11.0}),
    (s.UserProfile, "user_id", "Ana Maria"),
    (s.Health, "state", "zombie"),
    (s.Health, "pid", "one"),
    (s.ServiceTopics, "service", "Arbiter 2"),
    (s.ServiceTopics, "subscribes", "motivation"),
    (s.ServiceTopics, "cls", "c" * 201),
    (s.SupervisorStatus, "state", "sleepy"),
    (s.SupervisorStatus, "groups", {"devices": {"state": "gone", "services": []}}),
]

# Float fields to poison with NaN / inf, one per family that has floats.
FLOATS = [
    (s.LightReading, "level"),
    (s.TouchReading, "intensity"),
    (s.Feedback, "reward"),
    (s.HomeostasisState, "wellbeing"),
    (s.Tick, "dt"),
    (s.Tick, "t"),
    (s.Dopamine, "dopamine"),
    (s.Dopamine, "phi"),
    (s.Decision, "intensity"),
    (s.Expression, "duration"),
    (s.Health, "started_at"),
    (s.Health, "uptime"),
    (s.HomeostasisState, "reductions"),
    (s.UserProfile, "beta"),
]


def _with(model, field, value):
    return {**VALID[model], field: value}


def _poison(model, field, value):
    """``field`` set to ``value``, or to ``{key: value}`` for a dict of floats."""
    current = VALID[model].get(field)
    if isinstance(current, dict):
        return _with(model, field, {k: value for k in current} or {"x": value})
    return _with(model, field, value)


@pytest.mark.parametrize("model", list(VALID), ids=lambda m: m.__name__)
def test_valid_payload_round_trips_through_json(model):
    msg = model.model_validate(VALID[model], context=CTX)
    assert msg.v == SCHEMA_VERSION
    again = model.model_validate_json(msg.model_dump_json(), context=CTX)
    assert again == msg
    assert json.loads(msg.model_dump_json())["v"] == 1


@pytest.mark.parametrize(
    ("model", "field", "value"), INVALID, ids=[f"{m.__name__}.{f}={v!r}"[:60] for m, f, v in INVALID]
)
def test_wrong_type_or_out_of_range_is_rejected(model, field, value):
    with pytest.raises(ValidationError) as err:
        model.model_validate(_with(model, field, value), context=CTX)
    assert err.value.errors()[0]["loc"][0] == field


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize(("model", "field"), FLOATS, ids=[f"{m.__name__}.{f}" for m, f in FLOATS])
def test_non_finite_numbers_are_rejected(model, field, bad):
    with pytest.raises(ValidationError):
        model.model_validate(_poison(model, field, bad))


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_json_literals_are_rejected(literal):
    payload = '{"step": 1, "t": 1.0, "intensities": {"eat": %s}}' % literal
    with pytest.raises(ValidationError):
        s.Motivation.model_validate_json(payload)
    with pytest.raises(ValidationError):
        s.HomeostasisState.model_validate_json(
            '{"step": 1, "t": 1.0, "deficits": {"hunger": %s}, "wellbeing": 50}' % literal
        )


@pytest.mark.parametrize("deficit", [0.0, 0, 50.5, 100.0])
def test_deficit_bounds_are_inclusive(deficit):
    msg = s.HomeostasisState.model_validate(_with(s.HomeostasisState, "deficits", {"hunger": deficit}))
    assert msg.deficits["hunger"] == deficit


@pytest.mark.parametrize("model", list(VALID), ids=lambda m: m.__name__)
def test_extra_fields_are_rejected(model):
    with pytest.raises(ValidationError, match="extra"):
        model.model_validate({**VALID[model], "surprise": 1})


@pytest.mark.parametrize("model", list(VALID), ids=lambda m: m.__name__)
def test_other_schema_versions_are_rejected(model):
    with pytest.raises(ValidationError) as err:
        model.model_validate({**VALID[model], "v": 2})
    assert err.value.errors()[0]["loc"] == ("v",)
    assert model.model_validate({**VALID[model], "v": 1}).v == 1


def test_messages_are_immutable():
    msg = s.Tick(step=1, t=1.0, dt=1.0, mode="sim")
    with pytest.raises(ValidationError):
        msg.step = 2  # type: ignore[misc]


# (model, payload with an unknown name): checked only when a vocabulary is given.
UNKNOWN = [
    (s.Stimulus, _with(s.Stimulus, "name", "chocolate"), "stimulus 'chocolate'"),
    (s.Perception, _with(s.Perception, "present", {"chocolate": True}), "stimulus 'chocolate'"),
    (s.HomeostasisState, _with(s.HomeostasisState, "deficits", {"loneliness": 10.0}), "process 'loneliness'"),
    (s.Dopamine, _with(s.Dopamine, "action", "dance"), "action 'dance'"),
    (s.Motivation, _with(s.Motivation, "intensities", {"dance": 1.0}), "action 'dance'"),
    (s.Decision, _with(s.Decision, "action", "dance"), "action 'dance'"),
    (s.Decision, _with(s.Decision, "previous", "dance"), "action 'dance'"),
    (s.ActionCommand, _with(s.ActionCommand, "action", "dance"), "action 'dance'"),
    (s.ActionStatus, _with(s.ActionStatus, "action", "dance"), "action 'dance'"),
    (s.HomeostasisState, _with(s.HomeostasisState, "reductions", {"loneliness": 1.0}), "process 'loneliness'"),
    (s.HomeostasisState, _with(s.HomeostasisState, "action", "dance"), "action 'dance'"),
    (s.Motivation, _with(s.Motivation, "anticipation", {"dance": 1.0}), "action 'dance'"),
    (s.Motivation, _with(s.Motivation, "deficits", {"loneliness": 1.0}), "process 'loneliness'"),
    (s.Decision, _with(s.Decision, "wants", "dance"), "action 'dance'"),
    (s.UserProfile, _with(s.UserProfile, "beta", {"chocolate": 1.0}), "stimulus 'chocolate'"),
]


@pytest.mark.parametrize(("model", "payload", "what"), UNKNOWN, ids=[w for _, _, w in UNKNOWN])
def test_unknown_names_rejected_with_a_vocabulary(model, payload, what):
    with pytest.raises(ValidationError, match=f"unknown {what}"):
        model.model_validate(payload, context=CTX)
    with pytest.raises(ValidationError, match="unknown"):
        model.model_validate_json(json.dumps(payload), context=CTX)


@pytest.mark.parametrize(("model", "payload", "what"), UNKNOWN, ids=[w for _, _, w in UNKNOWN])
def test_unknown_names_accepted_without_a_vocabulary(model, payload, what):
    assert model.model_validate(payload) is not None
    assert model.model_validate(payload, context=Vocabulary().context()) is not None


def test_none_action_is_not_a_name_to_check():
    msg = s.Decision.model_validate(_with(s.Decision, "action", None), context=CTX)
    assert msg.action is None


def test_error_lists_the_known_names():
    with pytest.raises(ValidationError, match=r"known: \['broccoli', 'user', 'water'\]"):
        s.Stimulus.model_validate(_with(s.Stimulus, "name", "cake"), context=CTX)


@pytest.mark.parametrize("name", ["", "1abc", "a-b", "a b", "abc\n", "x" * 65])
def test_names_follow_the_name_pattern(name):
    with pytest.raises(ValidationError):
        s.Stimulus(name=name, present=True)


def test_every_message_family_is_covered_here():
    families = {m for m in vars(s).values() if isinstance(m, type) and issubclass(m, s.Message) and m is not s.Message}
    assert families == set(VALID), "add a valid payload (and invalid ones) for the new message"
    # the framework's keys carry every one of them, and its services declare no other
    assert set(catalog_of(ROBOT).values()) == set(VALID), "a key's model has no valid payload here"


# every message a robot's keys carry (a service's own included), from the catalog
DECLARED = sorted({*catalog_of(ROBOT).values(), *catalog_of(ROBOT_MOOD).values()}, key=lambda m: m.__name__)


@pytest.mark.parametrize("model", DECLARED, ids=lambda m: m.__name__)
def test_every_declared_message_is_versioned_strict_and_has_an_object_schema(model):
    assert issubclass(model, s.Message) and model.model_config.get("extra") == "forbid"
    assert model.model_config.get("frozen") is True
    assert model.model_fields["v"].default == SCHEMA_VERSION
    schema = model.model_json_schema()
    assert schema["type"] == "object" and "v" in schema["properties"]
    if model in VALID:
        with pytest.raises(ValidationError, match="extra"):
            model.model_validate({**VALID[model], "surprise": 1})


def test_a_services_own_message_is_declared():
    from tests.fixtures.mood import Mood

    assert Mood in DECLARED and Mood not in VALID


def test_sensor_models_cover_every_sensor_kind():
    """The registry is the one list of sensor kinds (schemas kept a second, SENSOR_MODELS)."""
    from minibus.config.devices import sensor_models

    assert not hasattr(s, "SENSOR_MODELS")
    assert sensor_models() == {
        "photosensor": s.LightReading,
        "rfid": s.RfidReading,
        "camera": s.CameraReading,
        "touch": s.TouchReading,
    }
    assert s.RfidReading(tag=None).tag is None
