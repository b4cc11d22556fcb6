"""The catalog (minibus.observe.catalog): every key a robot publishes and its model, from
what its services declare; a service outside minibus/ brings its own key and message."""

from __future__ import annotations

import pytest

from minibus.bus import schemas as s
from minibus.bus.keys import Keys
from minibus.config.runtime import REPO_ROOT, read_yaml
from minibus.config.spec import spec_of
from minibus.errors import ConfigError, UserError
from minibus.observe.catalog import catalog_of, framework
from minibus.service import Pub, Service
from tests.fixtures.mood import Mood

ROBOT = read_yaml(REPO_ROOT / "config" / "robot.yaml")
MOOD = {"name": "mood", "class": "tests.fixtures.mood:MoodService", "group": "perception"}
K = Keys(ROBOT["robot_id"])


def with_services(*extra: dict) -> dict:
    return {**ROBOT, "services": [*ROBOT["services"], *extra]}


class PubService(Service):
    """Declares a key of its own and framework keys (with the framework's models)."""

    def publications(self):
        return [
            Pub(self.keys.key("weather/today"), Mood),
            Pub(self.keys.decision(), s.Decision),
            Pub(self.keys.expression(), s.Expression),
        ]


class WrongModel(Service):
    def publications(self):
        return [Pub(self.keys.decision(), Mood)]


class Twice(Service):
    def publications(self):
        return [Pub(self.keys.key("mood"), s.Decision)]


class Readings(Service):
    """A wildcard framework key of several kinds, as the base Message and as a union."""

    def publications(self):
        return [
            Pub(self.keys.mock("*"), s.Message),
            Pub(self.keys.sensor("*"), s.LightReading | s.TouchReading | s.RfidReading | s.Message),
        ]


class TooNarrow(Service):
    def publications(self):
        return [Pub(self.keys.mock("*"), s.LightReading | s.TouchReading)]


def test_a_services_own_key_and_model_are_in_the_catalog():
    cat = catalog_of(with_services(MOOD))
    assert cat[K.key("mood")] is Mood and cat.model_for(K.key("mood")) is Mood
    assert cat.named("mood") == (K.key("mood"), Mood)
    assert "mood" in cat.names() and cat.models()["Mood"] is Mood
    assert K.key("mood") not in catalog_of(ROBOT)  # only when the config runs the service


def test_the_framework_keys_are_in_every_catalog():
    cat = catalog_of(ROBOT)
    assert framework(K.robot_id) == {k: v for k, v in cat.items()}  # robot.yaml's services add no key
    expected = {
        K.decision(): s.Decision,
        K.clock_tick(): s.Tick,
        K.clock_ack("*"): s.TickAck,
        K.health("*"): s.Health,
        K.dopamine("*"): s.Dopamine,
        K.sensor("rfid"): s.RfidReading,
        K.mock("touch"): s.TouchReading,
        K.supervisor("*"): s.SupervisorStatus,
    }
    assert expected.items() <= cat.items()
    assert cat.model_for(K.dopamine("eat")) is s.Dopamine and cat.model_for(K.action_status("eat")) is s.ActionStatus
    assert cat.model_for(K.alive("x")) is None and cat.model_for("mini/other/decision") is None


def test_pub_declarations_give_their_model_and_framework_keys_keep_theirs(monkeypatch):
    import sys
    import types

    mod = types.ModuleType("pub_fixture")
    mod.PubService, mod.WrongModel, mod.Twice = PubService, WrongModel, Twice
    monkeypatch.setitem(sys.modules, "pub_fixture", mod)
    cat = catalog_of(with_services({"name": "weather", "class": "pub_fixture:PubService"}))
    assert cat.model_for(K.key("weather/today")) is Mood
    assert cat[K.decision()] is s.Decision and cat[K.expression()] is s.Expression
    with pytest.raises(ConfigError, match="service 'bad': decision carries Decision .*not Mood"):
        catalog_of(with_services({"name": "bad", "class": "pub_fixture:WrongModel"}))
    with pytest.raises(ConfigError, match="service 'twice': mood carries Mood \\(declared by service 'mood'\\)"):
        catalog_of(with_services(MOOD, {"name": "twice", "class": "pub_fixture:Twice"}))


def test_a_generic_pub_on_a_wildcard_of_several_kinds_keeps_each_kinds_reading(monkeypatch):
    import sys
    import types

    mod = types.ModuleType("pub_fixture")
    mod.Readings, mod.TooNarrow = Readings, TooNarrow
    monkeypatch.setitem(sys.modules, "pub_fixture", mod)
    cat = catalog_of(with_services({"name": "readings", "class": "pub_fixture:Readings"}))
    assert dict(cat) == dict(framework(K.robot_id))  # every concrete key keeps its kind's reading
    assert cat.model_for(K.mock("photosensor")) is s.LightReading and cat.model_for(K.sensor("touch")) is s.TouchReading
    assert cat.model_for(K.mock("rfid")) is s.RfidReading
    with pytest.raises(
        ConfigError, match="service 'narrow': mock/\\* carries .*Reading .*not LightReading | TouchReading"
    ):
        catalog_of(with_services({"name": "narrow", "class": "pub_fixture:TooNarrow"}))


def test_a_pub_declaration_reaches_the_acl(monkeypatch):
    import sys
    import types

    from minibus.run.security import robot_rights

    mod = types.ModuleType("pub_fixture")
    mod.PubService = PubService
    monkeypatch.setitem(sys.modules, "pub_fixture", mod)
    _robot, rights = robot_rights(with_services(MOOD, {"name": "weather", "class": "pub_fixture:PubService"}))
    assert K.key("weather/today") in rights["weather"].put and K.decision() in rights["weather"].put
    assert K.key("mood") in rights["mood"].put and K.decision() in rights["mood"].subscribe
    assert K.key("mood") not in rights["arbiter"].put


def test_echo_hz_and_pub_find_a_services_own_key_by_its_name():
    from minibus.cli.hz import key_expr
    from minibus.observe.topics import resolve, schema

    cat = catalog_of(with_services(MOOD))
    assert resolve("mood", K, catalog=cat) == (K.key("mood"), Mood)
    assert resolve("mood", K, catalog=lambda: cat) == (K.key("mood"), Mood)
    assert resolve("decision", K, catalog=lambda: pytest.fail("a named topic needs no catalog")) == (
        K.decision(),
        s.Decision,
    )
    with pytest.raises(UserError, match="unknown topic 'moody'; known: .*, mood$"):
        resolve("moody", K, catalog=cat)
    with pytest.raises(UserError, match="unknown topic 'mood'"):
        resolve("mood", K, catalog=catalog_of(ROBOT))
    assert schema("Mood", cat) is Mood and schema("Stimulus") is s.Stimulus
    with pytest.raises(UserError, match="unknown schema 'Mood'"):
        schema("Mood")
    assert key_expr("mood", K) == (K.key("mood"), "mood")


def test_the_view_serves_a_services_own_key_with_its_schema():
    from minibus.observe.view import FoxgloveView, json_schema, known_keys
    from minibus.testing import service

    raw = with_services(MOOD)
    view = service(FoxgloveView, "view", {"keys": ["mood"], "topics": []}, config=raw, robot_id=K.robot_id)
    assert [(sub.key, sub.model) for sub in view.subscriptions()] == [(K.key("mood"), Mood)]
    assert known_keys(K, spec_of(raw).vocabulary, [], view.own()) == {K.key("mood"): Mood}
    assert json_schema(Mood)["title"] == "Mood" and "valence" in json_schema(Mood)["properties"]
    # in the config itself, the view is built by the catalog it reads: no recursion
    _robot_id, rights = __import__("minibus.run.security", fromlist=["x"]).robot_rights(
        {
            **raw,
            "services": [
                *raw["services"],
                {
                    "name": "foxglove",
                    "class": "minibus.observe.view:FoxgloveView",
                    "params": {"keys": ["mood"], "port": 0},
                },
            ],
        }
    )
    assert K.key("mood") in rights["foxglove"].subscribe
    blind = service(FoxgloveView, "view", {"keys": ["mood"]}, config=ROBOT, robot_id=K.robot_id)
    with pytest.raises(ConfigError, match="no service of the robot declares the key 'mood'"):
        blind.subscriptions()


def test_pub_raw_builds_a_services_own_message():
    from types import SimpleNamespace

    from minibus.cli.pub import _build

    cat = catalog_of(with_services(MOOD))
    args = SimpleNamespace(
        kind="raw", schema="Mood", key="mood", json='{"step": 1, "t": 1.0, "valence": 0.5}', unchecked=False
    )
    key, msg = _build(args, K, s.Vocabulary(), None, cat)
    assert key == K.key("mood") and msg == Mood(step=1, t=1.0, valence=0.5)
    with pytest.raises(ValueError):  # the model's own bounds hold
        _build(
            SimpleNamespace(**{**vars(args), "json": '{"step": 1, "t": 1.0, "valence": 3}'}),
            K,
            s.Vocabulary(),
            None,
            cat,
        )


def test_the_catalog_says_which_keys_services_bring():
    cat = catalog_of(with_services(MOOD))
    assert cat.owners == {K.key("mood"): "mood"} and cat.names(own=True) == ["mood"]
    assert catalog_of(ROBOT).owners == {}
