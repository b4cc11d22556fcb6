"""Expression manager arbitration over hand-written traces (no bus).

Trace of the first test (priority floor: ask_for 40, eat 50, blink/breathe 0)::

    t=0  breathe (liveliness, 1)        -> leds: pulse
    t=0  ask_for_broccoli (action, 0)   -> speaker: say, eyes: look      (effective 40)
    t=1  blink (liveliness, 1)          -> dropped: eyes held by ask_for (40 > 1)
    t=2  eat (action, 0)                -> speaker: chewing, eyes: happy (50 pre-empts 40)
    t=5  tick                           -> ask_for would be over (t=3) but holds nothing;
                                           eat (t=2+3=5) expires: speaker silence, eyes open
"""

import pytest

from services.expression import ExpressionTable
from services.expression.logic import DEFAULT_DEFINITIONS


def arbiter():
    """The shipped robot's expression manager's arbiter (actions' expressions and asks from its processes)."""
    from minibus.config.runtime import default_config_path, read_yaml
    from minibus.config.spec import RobotSpec
    from minibus.service import ServiceContext
    from services.expression import ExpressionManager

    spec = RobotSpec.from_mapping(read_yaml(default_config_path()))
    return ExpressionManager(ServiceContext.of(ExpressionManager, spec, "expression")).arbiter


def short(cmds):
    return [(c.kind, c.command, c.expression) for c in cmds]


def test_priority_preempts_and_lower_is_dropped_and_expiry_rests_the_resource():
    a = arbiter()
    assert short(a.request("breathe", "idle_motion", 1, 10.0, 0.0, {"rate": 0.3})) == [("leds", "pulse", "breathe")]
    out = a.request("ask_for_broccoli", "eat", 0, 3.0, 0.0)
    assert short(out) == [("speaker", "say", "ask_for_broccoli"), ("eyes", "look", "ask_for_broccoli")]
    assert out[0].params == {"text": "I'm hungry, can I have some broccoli?"}
    assert a.request("blink", "idle_motion", 1, 0.5, 1.0) == []
    assert a.dropped == 1
    assert short(a.request("eat", "eat", 0, 3.0, 2.0)) == [("speaker", "play_sound", "eat"), ("eyes", "show", "eat")]
    assert a.holders() == {"eyes": "eat", "leds": "breathe", "speaker": "eat"}
    assert a.expire(4.9) == []
    assert short(a.expire(5.0)) == [("eyes", "open", None), ("speaker", "silence", None)]
    assert a.holders() == {"leds": "breathe"}
    # eyes free again: a blink goes through
    assert short(a.request("blink", "idle_motion", 1, 0.5, 5.0)) == [("eyes", "blink", "blink")]


def test_equal_priority_the_newer_wins_and_a_repeat_only_extends_the_hold():
    a = arbiter()
    a.request("breathe", "idle_motion", 1, 2.0, 0.0, {"rate": 0.2})
    assert a.request("breathe", "idle_motion", 1, 2.0, 1.0, {"rate": 0.2}) == []  # repeat: extends to t=3
    assert a.expire(2.5) == []
    out = a.request("breathe", "idle_motion", 1, 2.0, 2.6, {"rate": 0.4})  # changed rate: re-sent
    assert short(out) == [("leds", "pulse", "breathe")] and out[0].params["rate"] == 0.4
    assert short(a.request("sleep", "sleep", 0, 10.0, 3.0)) == [
        ("eyes", "close", "sleep"),
        ("speaker", "play_sound", "sleep"),
    ]
    out = a.request("play", "play", 50, 5.0, 4.0)  # equal priority to sleep: the newer wins
    assert short(out) == [("speaker", "play_music", "play"), ("motors", "dance", "play"), ("eyes", "show", "play")]


def test_a_preempted_expression_keeps_its_other_resources_until_it_expires():
    a = arbiter()
    a.request("play", "play", 0, 10.0, 0.0)  # speaker, motors, eyes
    a.request("ask_for_water", "drink", 60, 2.0, 1.0)  # takes speaker and eyes
    assert a.holders() == {"eyes": "ask_for_water", "motors": "play", "speaker": "ask_for_water"}
    assert short(a.expire(3.0)) == [("eyes", "open", None), ("speaker", "silence", None)]
    assert short(a.expire(10.0)) == [("motors", "rest", None)]


def test_all_or_nothing_when_one_resource_is_held_higher():
    a = arbiter()
    a.request("blink", "idle_motion", 0, 5.0, 0.0)  # eyes
    a.request("eat", "eat", 80, 5.0, 0.0)  # speaker + eyes, pre-empts blink
    assert a.request("ask_for_user", "play", 40, 2.0, 1.0) == []  # needs eyes/speaker held at 80
    assert a.holders() == {"eyes": "eat", "speaker": "eat"}


def test_unknown_and_stale_requests_are_dropped():
    a = arbiter()
    assert a.request("dance_wildly", "x", 0, 1.0, 0.0) == []
    assert a.unknown == {"dance_wildly"} and a.dropped == 1
    a.expire(10.0)
    assert a.request("blink", "idle_motion", 0, 1.0, 5.0) == []  # over before it arrived
    assert a.dropped == 2


def test_request_params_override_definition_params_and_custom_tables():
    table = ExpressionTable(
        {
            **DEFAULT_DEFINITIONS,
            "wave": {"priority": 20, "commands": {"motors": {"command": "wave", "params": {"arm": "left"}}}},
        },
        phrases={"water": "Water, please!"},
    )
    assert table.commands("wave", {"arm": "right", "other": 1}) == {"motors": ("wave", {"arm": "right"})}
    assert table.commands("ask_for_water")["speaker"] == ("say", {"text": "Water, please!"})
    assert table.commands("ask_for_cake")["speaker"] == ("say", {"text": "Can I have some cake?"})
    assert "ask_for_" not in table
    with pytest.raises(ValueError, match="unknown resource 'tail'"):
        ExpressionTable({"wag": {"commands": {"tail": {"command": "wag"}}}})
