"""Key expressions: one builder per key family, all under mini/<robot_id>/."""

import pytest

from minibus.bus import schemas as s
from minibus.bus.keys import Keys, check_segment

K = Keys("mini")

EXPECTED = [
    (K.sensor("rfid"), "mini/mini/sensor/rfid"),
    (K.mock("rfid"), "mini/mini/mock/rfid"),
    (K.user_profile(), "mini/mini/user/profile"),
    (K.stimulus("broccoli"), "mini/mini/stimulus/broccoli"),
    (K.perception(), "mini/mini/perception"),
    (K.feedback(), "mini/mini/feedback"),
    (K.homeostasis_state(), "mini/mini/homeostasis/state"),
    (K.clock_tick(), "mini/mini/clock/tick/*"),
    (K.clock_tick(3), "mini/mini/clock/tick/3"),
    (K.clock_ack("dopamine"), "mini/mini/clock/ack/dopamine"),
    (K.dopamine("eat"), "mini/mini/dopamine/eat"),
    (K.motivation(), "mini/mini/motivation"),
    (K.decision(), "mini/mini/decision"),
    (K.action_command("eat"), "mini/mini/action/eat/command"),
    (K.action_status("eat"), "mini/mini/action/eat/status"),
    (K.expression(), "mini/mini/expression"),
    (K.actuator("leds"), "mini/mini/actuator/leds"),
    (K.health("arbiter"), "mini/mini/health/arbiter"),
    (K.alive("arbiter"), "mini/mini/alive/arbiter"),
    (K.supervisor("supervisor_12"), "mini/mini/supervisor/supervisor_12"),
    (K.all(), "mini/mini/**"),
    (K.topics("arbiter"), "mini/mini/topics/arbiter"),
    (K.relative(K.action_status("eat")), "action/eat/status"),
    (K.key("mood"), "mini/mini/mood"),
    (K.key("mood/state"), "mini/mini/mood/state"),
    (K.key("mood/*"), "mini/mini/mood/*"),
    (K.relative("mini/other/decision"), "mini/other/decision"),
]


@pytest.mark.parametrize(("key", "expected"), EXPECTED, ids=[e for _, e in EXPECTED])
def test_every_key_function(key, expected):
    assert key == expected


def test_every_key_function_is_covered_here():
    tested = {
        "sensor",
        "mock",
        "user_profile",
        "stimulus",
        "perception",
        "feedback",
        "homeostasis_state",
        "clock_tick",
        "clock_ack",
        "dopamine",
        "motivation",
        "decision",
        "action_command",
        "action_status",
        "expression",
        "actuator",
        "health",
        "alive",
        "all",
        "service_of",
        "topics",
        "relative",
        "supervisor",
        "key",
    }
    public = {n for n in dir(Keys) if not n.startswith("_") and callable(getattr(Keys, n))}
    assert public == tested, "add the new key function to EXPECTED"


def test_robot_prefix_is_in_every_key():
    keys = Keys("robot-2.lab")
    assert keys.prefix == "mini/robot-2.lab"
    assert keys.robot_id == "robot-2.lab"
    assert keys.sensor("camera") == "mini/robot-2.lab/sensor/camera"
    assert keys.action_status("sleep") == "mini/robot-2.lab/action/sleep/status"
    assert keys.all() == "mini/robot-2.lab/**"


@pytest.mark.parametrize(
    "build",
    [
        lambda k: k.sensor("*"),
        lambda k: k.stimulus("*"),
        lambda k: k.clock_ack("*"),
        lambda k: k.dopamine("*"),
        lambda k: k.health("*"),
        lambda k: k.alive("*"),
    ],
)
def test_star_is_a_one_level_wildcard(build):
    key = build(K)
    assert key.endswith("/*") and key.count("*") == 1


def test_wildcard_in_the_middle_of_a_key():
    assert K.action_status("*") == "mini/mini/action/*/status"
    assert K.action_command("*") == "mini/mini/action/*/command"


@pytest.mark.parametrize("bad", ["", "a/b", "**", "a*", "$x", "a b", "ä", "x?", "#", "a\n"])
def test_invalid_segments_are_rejected(bad):
    with pytest.raises(ValueError, match="invalid"):
        K.stimulus(bad)
    with pytest.raises(ValueError, match="invalid"):
        check_segment(bad)


@pytest.mark.parametrize("bad", ["", "a/b", "*x", "$robot"])
def test_invalid_robot_id_is_rejected(bad):
    with pytest.raises(ValueError, match="robot id"):
        Keys(bad)


def test_error_names_what_was_invalid():
    with pytest.raises(ValueError, match="invalid sensor kind 'a/b'"):
        K.sensor("a/b")
    with pytest.raises(ValueError, match="invalid service name"):
        K.health("x y")


def test_non_string_segment_is_rejected():
    with pytest.raises(ValueError):
        check_segment(3)  # type: ignore[arg-type]


def test_service_of_reads_the_segment_under_a_family():
    assert K.service_of("mini/mini/alive/arbiter", "alive") == "arbiter"
    assert K.service_of("mini/mini/health/clock", "health") == "clock"
    assert K.service_of("mini/mini/action/eat/status", "action") == "eat"
    with pytest.raises(ValueError, match="not under"):
        K.service_of("mini/other/alive/arbiter", "alive")


@pytest.mark.parametrize("bad", ["", "a//b", "a b", "$x/y", "a*"])
def test_a_services_own_key_is_checked_segment_by_segment(bad):
    with pytest.raises(ValueError, match="invalid key segment"):
        K.key(bad)


def test_every_message_family_has_its_model_in_one_place():
    from minibus.bus.keys import HELPERS, MESSAGES, builtin_models

    public = {n for n in dir(Keys) if not n.startswith("_") and callable(getattr(Keys, n))}
    assert set(MESSAGES) | set(HELPERS) == public and not set(MESSAGES) & set(HELPERS)
    models = builtin_models(K, {"rfid": s.RfidReading})
    assert models[K.sensor("rfid")] is models[K.mock("rfid")] is s.RfidReading
    assert models[K.action_status("*")] is s.ActionStatus and models[K.clock_tick()] is s.Tick
    assert K.alive("*") not in models and K.sensor("camera") not in models
