"""``minibus graph``'s matching and assembly, from scripted service answers."""

from __future__ import annotations

from minibus.bus.schemas import ServiceTopics
from minibus.observe.graph import build, covered, declared, intersects, publications


def test_key_expressions_intersect_like_zenohs():
    assert intersects("action/eat/status", "action/*/status")
    assert intersects("action/*/command", "action/eat/command")
    assert not intersects("action/eat/status", "action/*/command")
    assert intersects("sensor/rfid", "**") and intersects("a/b/c", "a/**") and intersects("a", "a/**")
    assert not intersects("a/b", "a/*/c") and not intersects("dopamine/*", "motivation")
    assert intersects("clock/tick/*", "clock/tick/4") and not intersects("clock/tick/4", "clock/tick/2")
    assert covered("stimulus/water", ["stimulus/*"]) and not covered("stimulus/water", ["perception"])


def test_declared_keys_are_the_services_own_declarations_relative_to_the_robot():
    # the graph shows what Service.topics() declares (what the security ACL is derived from)
    from types import SimpleNamespace

    from minibus.bus.keys import Keys
    from minibus.service import Topics

    keys = Keys("mini")
    fake = SimpleNamespace(
        keys=keys,
        topics=lambda: Topics(
            publishes=(keys.sensor("rfid"), keys.health("rfid"), keys.clock_ack("rfid")),
            subscribes=(),
            queryables=(),
            tokens=(),
        ),
    )
    assert declared(fake) == ["sensor/rfid", "health/rfid", "clock/ack/rfid"]


def topics(name, subs, decl, published=()):
    return ServiceTopics(
        service=name, cls="m:C", subscribes=list(subs), declared=[*decl, f"health/{name}"], published=list(published)
    )


def test_build_joins_publishers_and_subscribers_by_intersection():
    answers = [
        topics("arbiter", ["motivation", "action/*/status"], ["decision", "action/*/command"], ["decision"]),
        topics("eat", ["action/eat/command", "decision"], ["action/eat/status"], ["action/eat/status", "odd/key"]),
        topics("dopamine", ["perception"], ["motivation"]),
    ]
    g = build(["arbiter", "eat", "ghost"], answers)
    rows = {s["service"]: s for s in g["services"]}
    assert rows["ghost"] == {
        "service": "ghost",
        "alive": True,
        "class": None,
        "publishes": None,
        "subscribes": None,
        "undeclared": None,
    }
    assert rows["eat"]["undeclared"] == ["odd/key"] and rows["arbiter"]["undeclared"] == []
    assert rows["dopamine"]["alive"] is False  # answered, but no token
    assert rows["eat"]["publishes"] == ["action/eat/status", "odd/key"]  # an undeclared key seen is shown
    t = {row["key"]: row for row in g["topics"]}
    assert t["action/*/command"] == {"key": "action/*/command", "publishers": ["arbiter"], "subscribers": ["eat"]}
    assert t["action/eat/status"]["subscribers"] == ["arbiter"]
    assert t["motivation"] == {"key": "motivation", "publishers": ["dopamine"], "subscribers": ["arbiter"]}
    assert "health/eat" not in t and "health/eat" in {r["key"] for r in build([], answers, True)["topics"]}
    assert publications(answers[0]) == ["action/*/command", "decision", "health/arbiter"]
