"""The Foxglove layout in config/foxglove/ names only channels and fields the view serves."""

from __future__ import annotations

import json
import re

from minibus.bus.keys import Keys
from minibus.config.runtime import REPO_ROOT, read_yaml
from minibus.config.spec import vocabulary_of
from minibus.observe.view import DEFAULT_TOPICS, json_schema, known_keys, topic_of

LAYOUT = json.loads((REPO_ROOT / "config" / "foxglove" / "minibus-layout.json").read_text())
RAW = read_yaml(REPO_ROOT / "config" / "robot.yaml")


def _paths(node) -> list[str]:
    """Every topic path (``/topic`` or ``/topic.field.sub``) in a panel config."""
    if isinstance(node, dict):
        return [p for k, v in node.items() for p in ([v] if k in ("value", "topicPath") else _paths(v))]
    if isinstance(node, list):
        return [p for v in node for p in _paths(v)]
    return []


def _panels(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _panels(node["first"]) + _panels(node["second"])


def test_layout_names_served_channels_and_existing_fields():
    keys = Keys(RAW["robot_id"])
    served = {
        topic_of(k, keys.prefix): m for k, m in known_keys(keys, vocabulary_of(RAW), list(DEFAULT_TOPICS)).items()
    }
    assert {f"/dopamine/{p['action']}" for p in RAW["processes"]} <= set(served)
    paths = _paths(LAYOUT["configById"])
    assert len(paths) >= 10
    for path in paths:
        topic, _, fields = path.partition(".")
        assert topic in served, f"{path}: the view serves no channel {topic}"
        schema = json_schema(served[topic])
        props = schema["properties"]
        for i, field in enumerate(f for f in fields.split(".") if f):
            if i == 0:
                assert field in props, f"{path}: {served[topic].__name__} has no field {field!r}"
            else:  # a key of a mapping field: a deficit name of the config
                assert field in {p["deficit"] for p in RAW["processes"]}, path


def test_layout_has_the_promised_panels():
    kinds = {pid.split("!")[0] for pid in LAYOUT["configById"]}
    assert {"Plot", "Table"} <= kinds
    assert sorted(_panels(LAYOUT["layout"])) == sorted(LAYOUT["configById"])
    dopamine = [p["value"] for p in LAYOUT["configById"]["Plot!dopamine"]["paths"]]
    assert all(re.fullmatch(r"/dopamine/[a-z]+\.dopamine", v) for v in dopamine)
    assert any(p["value"] == "/homeostasis/state.wellbeing" for p in LAYOUT["configById"]["Plot!wellbeing"]["paths"])
    assert LAYOUT["configById"]["Table!decisions"]["topicPath"] == "/decision"
