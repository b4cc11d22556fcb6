"""Who may do what on a secured robot's bus: the rights derived from the services' declared
topics (no bus), and the router's settings kept apart from the services'."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from minibus.bus import BusSettings, zenoh_config
from minibus.bus.secdir import OPERATOR, SUPERVISOR
from minibus.config.paths import REPO_ROOT
from minibus.config.spec import parse_runtime
from minibus.errors import ConfigError
from minibus.run.security import access_control, read_acl, robot_rights

CONFIG = REPO_ROOT / "config" / "robot.yaml"


@pytest.fixture(scope="module")
def rights():
    raw = yaml.safe_load(CONFIG.read_text())
    robot_id, rights = robot_rights(raw)
    assert robot_id == "mini"
    return rights


def test_each_service_may_publish_only_the_keys_it_owns(rights):
    assert set(rights["perception"].put) == {
        "mini/mini/stimulus/*",
        "mini/mini/perception",
        "mini/mini/feedback",
        "mini/mini/health/perception",
        "mini/mini/clock/ack/perception",
    }
    # what a service reads is not what it may write: the dopamine engine reads feedback
    assert "mini/mini/feedback" in rights["dopamine"].subscribe
    assert not any(k.endswith(("feedback", "stimulus/*", "decision")) for k in rights["dopamine"].put)
    assert set(rights["leds"].put) == {"mini/mini/health/leds", "mini/mini/clock/ack/leds"}
    assert rights["leds"].subscribe == ["mini/mini/actuator/leds"]
    # one identity per service of a group: the sensors of `devices` each own only their reading
    assert "mini/mini/sensor/rfid" in rights["rfid"].put and "mini/mini/sensor/rfid" not in rights["camera"].put
    # ticks only from the supervisor (the clock), decisions and commands only from the arbiter
    for name, r in rights.items():
        assert ("mini/mini/clock/tick/*" in r.put) == (name == SUPERVISOR), name
        assert ("mini/mini/decision" in r.put) == (name == "arbiter"), name


def test_the_operator_injects_only_what_a_person_would(rights):
    op = rights[OPERATOR]
    assert set(op.put) == {"mini/mini/stimulus/*", "mini/mini/feedback", "mini/mini/sensor/*", "mini/mini/mock/*"}
    assert op.subscribe == ["mini/mini/**"] and op.query == ["mini/mini/health/*"]


def test_acl_rules_never_let_a_reader_write(rights):
    acl = access_control(rights, "mini/mini/**")
    assert acl["default_permission"] == "deny" and acl["enabled"] is True
    by_id = {r["id"]: r for r in acl["rules"]}
    for rule in acl["rules"]:
        assert rule["permission"] == "allow" and len(rule["flows"]) == 1
        if rule["flows"] == ["ingress"] and "put" in rule["messages"]:
            assert rule["id"].endswith("-put")  # the only ingress rule that carries data
    assert by_id["dopamine-put"]["key_exprs"] == [
        "mini/mini/dopamine/sleep",
        "mini/mini/dopamine/eat",
        "mini/mini/dopamine/drink",
        "mini/mini/dopamine/play",
        "mini/mini/motivation",
        "mini/mini/health/dopamine",
        "mini/mini/clock/ack/dopamine",
    ]
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert subjects["leds"] == {"id": "leds", "cert_common_names": ["leds"]}
    assert access_control(rights, "mini/mini/**", "usrpwd")["subjects"][0].keys() == {"id", "usernames"}


def test_shipped_acl_example_is_the_one_derived_from_the_shipped_config(rights):
    """config/zenoh/acl.json5 matched subjects by interface (any local process got in);
    now it is what `minibus security init` derives from config/robot.yaml."""
    shipped = read_acl(REPO_ROOT / "config" / "zenoh" / "acl.json5")
    assert shipped == access_control(rights, "mini/mini/**")
    assert all("interfaces" not in s for s in shipped["subjects"])


def test_a_router_setting_in_the_services_zenoh_entries_is_an_error():
    """An ACL merged into bus.zenoh was applied to every service session too: the robot
    started, nothing was delivered, and it never said why. Now it is refused up front."""
    acl = {"enabled": True, "default_permission": "deny", "rules": [], "subjects": [], "policies": []}
    with pytest.raises(ConfigError, match=r"bus\.zenoh.*access_control.*bus\.router_zenoh"):
        parse_runtime({"bus": {"zenoh": {"access_control": acl}}}, "bus.zenoh")
    with pytest.raises(ConfigError, match="dictionary_file"):
        parse_runtime({"bus": {"zenoh": {"transport/auth/usrpwd/dictionary_file": "/x"}}})
    settings = BusSettings(router_zenoh={"access_control": acl}, zenoh={"transport/link/tx/lease": 5000})
    router = json.loads(str(zenoh_config(settings, "router")))
    service = json.loads(str(zenoh_config(settings, "service")))
    assert router["access_control"]["enabled"] is True and service["access_control"]["enabled"] is False
    assert service["transport"]["link"]["tx"]["lease"] == 5000
    assert router["transport"]["link"]["tx"]["lease"] != 5000


def test_a_secured_service_session_needs_an_identity(tmp_path: Path):
    from minibus.run.security import init

    sec = init(tmp_path / "sec", {"robot_id": "r1", "services": []}, auth="usrpwd")
    assert sec.identities == ["router", SUPERVISOR, OPERATOR]
    settings = BusSettings(mode="client", connect=["tcp/127.0.0.1:1"], security=str(sec.path))
    with pytest.raises(ValueError, match="identity"):
        zenoh_config(settings)
    conf = json.loads(str(zenoh_config(settings, identity=OPERATOR)))
    assert conf["transport"]["auth"]["usrpwd"]["user"] == OPERATOR
    assert settings.connect == ["tcp/127.0.0.1:1"]  # user/password keeps tcp/
    with pytest.raises(ConfigError, match="no identity 'leds'"):
        zenoh_config(settings, identity="leds")
    assert (sec.path / "passwords" / OPERATOR).stat().st_mode & 0o077 == 0
    dictionary = (sec.path / "router-passwords.txt").read_text().split()
    assert [line.split(":")[0] for line in dictionary] == [SUPERVISOR, OPERATOR]


def test_docker_compose_runs_the_secured_router_and_the_open_example_stays_on_loopback():
    """docker/compose.yaml published an unauthenticated router on all interfaces (0.0.0.0)."""
    import zenoh

    compose = yaml.safe_load((REPO_ROOT / "docker" / "compose.yaml").read_text())
    router, robot = compose["services"]["zenoh"], compose["services"]["minibus"]
    assert router["command"] == ["-c", "/zenoh/security/router.json5"]
    assert any(v.startswith("../security:/zenoh/security") for v in router["volumes"])
    assert robot["command"][robot["command"].index("--security") + 1] == "/app/security"
    assert robot["command"][robot["command"].index("--connect") + 1].startswith("tls/")
    # the example without authentication listens on loopback only
    conf = json.loads(str(zenoh.Config.from_file(str(REPO_ROOT / "config" / "zenoh" / "router.json5"))))
    assert [ep.rsplit(":", 1)[0] for ep in conf["listen"]["endpoints"]] == ["tcp/127.0.0.1"]
    # tls.json5 demands client certificates
    tls = json.loads(str(zenoh.Config.from_file(str(REPO_ROOT / "config" / "zenoh" / "tls.json5"))))
    assert tls["transport"]["link"]["tls"]["enable_mtls"] is True


def test_a_security_directory_that_does_not_fit_the_config_is_refused_before_start(tmp_path: Path):
    from minibus.run.security import check, init

    raw = {
        "robot_id": "r1",
        "services": [{"name": "talker", "class": "minibus.testing.demo:Talker"}],
        "bus": {"endpoint": "tcp/127.0.0.1:7000"},
    }
    directory = init(tmp_path / "sec", raw).path
    config = parse_runtime({**raw, "bus": {**raw["bus"], "security": str(directory)}})
    assert config.bus.endpoint == "tls/127.0.0.1:7000"
    assert check(directory, raw, config).identities == ["router", "talker", SUPERVISOR, OPERATOR]
    elsewhere = parse_runtime({**raw, "bus": {"endpoint": "tcp/10.0.0.5:7000", "security": str(directory)}})
    with pytest.raises(ConfigError, match="names localhost, 127.0.0.1, not 10.0.0.5"):
        check(directory, raw, elsewhere)
    # a service that now publishes more than the ACL was made for: the ACL is outdated
    listener = {**raw, "services": [{"name": "talker", "class": "minibus.testing.demo:Listener"}]}
    with pytest.raises(ConfigError, match="does not match the services"):
        check(directory, listener, config)
    with pytest.raises(ConfigError, match="no security.json"):
        parse_runtime({"bus": {"security": str(tmp_path / "nothing")}})
