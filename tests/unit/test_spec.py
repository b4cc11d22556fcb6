"""The robot spec: the whole robot.yaml validated once, cross-references included.

What was seen on a7b92ce: ``clock.dt: 2`` with ``dopamine.dt: 1`` was accepted; a fifth
process whose stimulus no device perceives started with no error (the simulated user
sent it as an RFID tag, perception knew only broccoli and water); action services had to
be copied by hand and nothing said one was missing; ``clock.max_resends`` was not
settable from YAML; RFID tags, stimuli of user profiles and phrases were hard-coded.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from minibus.bus.schemas import LightReading, TouchReading
from minibus.config.runtime import default_config_path, read_yaml
from minibus.config.spec import RobotSpec, parse_runtime
from minibus.errors import ConfigError
from minibus.run.inprocess import InProcess
from services.perception.logic import Perception, PerceptionParams
from services.simuser import Scenario, SimUser, senses_of

ROBOT = read_yaml(default_config_path())

SOCIAL = {
    "name": "social",
    "deficit": "loneliness",
    "ideal": 100,
    "rate": -0.3,
    "stimulus": "caress",
    "action": "cuddle",
    "effect": 6,
    "sensor": {"device": "touch", "gesture": "caress"},
    "ask": "I'm lonely, will you cuddle me?",
}


def robot(**changes) -> dict:
    raw = copy.deepcopy(ROBOT)
    raw.update(copy.deepcopy(changes))
    return raw


def five() -> dict:
    return robot(processes=[*ROBOT["processes"], SOCIAL])


def error(raw) -> str:
    with pytest.raises(ConfigError) as exc:
        RobotSpec.from_mapping(raw, "robot.yaml")
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_action_services_are_derived_from_the_processes_unless_declared():
    spec = RobotSpec.from_mapping(five(), "robot.yaml")
    actions = {s.name: s.params for s in spec.runtime.services if s.cls == "services.actions:ActionService"}
    assert actions == {a: {"action": a} for a in ("sleep", "eat", "drink", "play", "cuddle")}
    declared = robot(
        services=[
            *ROBOT["services"],
            {
                "name": "eat",
                "class": "services.actions:ActionService",
                "group": "actions",
                "params": {"action": "eat", "ask_every": 5},
            },
        ]
    )
    spec = RobotSpec.from_mapping(declared)
    eat = [s for s in spec.runtime.services if s.params.get("action") == "eat"]
    assert len(eat) == 1 and eat[0].params["ask_every"] == 5
    assert parse_runtime(five()).services[-1].name == "cuddle"  # what the supervisor runs


def test_the_vocabulary_and_bindings_come_from_the_processes():
    spec = RobotSpec.from_mapping(five())
    assert spec.vocabulary.stimuli == {"lights_off", "broccoli", "water", "user", "caress"}
    assert spec.vocabulary.actions == {"sleep", "eat", "drink", "play", "cuddle"}
    assert {s: p.device.name for s, p in spec.perceived.items()} == {
        "lights_off": "photosensor",
        "broccoli": "rfid",
        "water": "rfid",
        "user": "camera",
        "caress": "touch",
    }
    assert spec.user_stimulus == "user" and spec.presence_devices == ["camera"]
    assert spec.asks["caress"] == "I'm lonely, will you cuddle me?"


def _service(raw: dict, name: str) -> dict:
    return next(s for s in raw["services"] if s["name"] == name)


def _rename_stimulus(raw: dict, old: str, new: str) -> None:
    """A process's stimulus renamed in robot.yaml, the user profiles left as they are."""
    for p in raw["processes"]:
        if p["stimulus"] == old:
            p["stimulus"] = new


@pytest.mark.parametrize(
    "change, where, what",
    [
        # a stimulus no sensor can perceive: the process's device is read by no service
        (
            lambda r: r.update(services=[s for s in r["services"] if s["name"] != "touch"]),
            "processes.social.sensor",
            "no sensor service reads a 'touch' device, so stimulus 'caress' can never be perceived",
        ),
        (lambda r: r["processes"][4].pop("sensor"), "processes.social.sensor", "has no sensor binding"),
        (
            lambda r: r["processes"][4]["sensor"].update(device="sonar"),
            "processes.social.sensor.device",
            "unknown sensor kind 'sonar'",
        ),
        (lambda r: r["processes"][4]["sensor"].pop("gesture"), "processes.social.sensor.gesture", "names its gesture"),
        (
            lambda r: r["processes"][4].update(sensor={"device": "touch", "gesture": "pat"}),
            "processes.social.sensor.gesture",
            "Input should be 'caress' or 'hit'",
        ),
        (
            lambda r: r["processes"][4].update(sensor={"device": "rfid", "tag": "broccoli"}),
            "processes.social.sensor.tag",
            "tag 'broccoli' of rfid already means 'broccoli'",
        ),
        # a dt that disagrees (accepted on a7b92ce: homeostasis integrated the tick's dt, the engine its own)
        (lambda r: r["clock"].update(dt=2.0), "clock.dt", "2 disagrees with homeostasis.dt and dopamine.dt (1)"),
        # an action service for no process's action
        (
            lambda r: r["services"].append(
                {"name": "dance", "class": "services.actions:ActionService", "params": {"action": "dance"}}
            ),
            "services.dance.params.action",
            "unknown action 'dance'",
        ),
        (
            lambda r: r["services"][0]["params"].update(device="sonar"),
            "services.photosensor.params.device",
            "unknown sensor kind 'sonar'",
        ),
        (
            lambda r: r["services"][4]["params"].update(kind="arm"),
            "services.leds.params.kind",
            "unknown actuator kind 'arm'",
        ),
        (lambda r: r["services"].append({"name": "x", "class": "services.nope:Nothing"}), "services.x.class", "nope"),
        (lambda r: r.update(devices={"touch": {"sense": "level"}}), "devices", "device kind 'touch' is built in"),
        (lambda r: r.update(sensors={}), "sensors", "unknown section"),
        (lambda r: r["homeostasis"].update(dt=0), "homeostasis.dt", "greater than 0"),
        # what a child process died on 13-18 s after a "valid" start (review): its params, its
        # adapter, the files it names
        (
            lambda r: _service(r, "arbiter").setdefault("params", {}).update(resume_windw=10),
            "services.arbiter.params",
            "resume_windw: unknown key",
        ),
        (
            lambda r: _service(r, "rfid")["params"].update(adapter="hardware_adapters.mock.rfid:MockRfdi"),
            "services.rfid.params.adapter",
            "has no attribute 'MockRfdi'",
        ),
        (
            lambda r: _service(r, "users").setdefault("params", {}).update(directory="/nonexistent-profiles"),
            "services.users.params.directory",
            "/nonexistent-profiles",
        ),
        (
            lambda r: _rename_stimulus(r, "water", "juice"),
            "services.users.params.directory",
            "unknown stimulus 'water'",
        ),
        (
            lambda r: _service(r, "simuser").setdefault("params", {}).update(scenario="/nonexistent.yaml"),
            "services.simuser.params.scenario",
            "/nonexistent.yaml does not exist",
        ),
        # what a service is narrowed to, too (review: the robot started, then idle motion died)
        (
            lambda r: _service(r, "idle_motion")["params"].update(sleep_action="nap"),
            "services.idle_motion.params",
            "sleep_action 'nap' is not an action",
        ),
    ],
)
def test_every_cross_reference_is_checked_at_load_with_its_path(change, where, what):
    raw = five()
    change(raw)
    msg = error(raw)
    assert msg.startswith(f"robot.yaml: {where}: ") and what in msg, msg


def test_one_dt_and_max_resends_from_yaml_reach_the_clock():
    raw = robot(clock={"max_resends": 3, "ack_timeout": 1.5})
    raw["homeostasis"] = {**raw["homeostasis"], "dt": 0.5}
    raw["dopamine"] = {**raw["dopamine"], "dt": 0.5}
    spec = RobotSpec.from_mapping(raw)
    assert spec.runtime.clock.dt == 0.5 and spec.runtime.clock.max_resends == 3  # dt: the model's
    run = InProcess(spec, sim=True, steps=1)
    clock = run.robots[0].clock
    assert clock.config.dt == 0.5 and clock.config.max_resends == 3


def test_perception_perceives_a_gesture_stimulus_for_its_hold_time():
    spec = RobotSpec.from_mapping(five())
    p = Perception(PerceptionParams(), spec.perceived.values())
    assert p.touch("touch", TouchReading(gesture="caress", intensity=1.0, t=10.0)) == 1.0
    assert p.step(10.0)[0] == [("caress", True)]
    assert p.step(12.5)[1]["caress"] and p.step(13.0)[0] == [("caress", False)]  # hold: 3 s
    p.touch("touch", TouchReading(gesture="hit", intensity=1.0, t=14.0))
    assert not p.step(14.0)[1]["caress"]


def test_the_simulated_user_brings_each_stimulus_on_its_own_device():
    """a7b92ce sent any stimulus but lights_off and user as an RFID tag (caress on the RFID reader)."""
    spec = RobotSpec.from_mapping(five())
    model = spec.model
    u = SimUser(
        Scenario(delay_min=1, delay_max=1),
        dict(zip(model.stimulus_names, model.action_names)),
        np.random.default_rng(0),
        senses_of(spec.perceived.values()),
        feedback_device="touch",
    )
    u.heard_expression("ask_for_caress", 0.0)
    assert {c.kind for c in u.step(0.0)} == {"photosensor", "rfid", "camera"}  # the default world
    brought = [c for t in (1.0, 2.0, 3.0) for c in u.step(t)]
    assert brought and all(c.kind == "touch" and c.reading.gesture == "caress" for c in brought)
    assert len(brought) == 3  # touched every step while it is in place
    u.heard_status("cuddle", "running")
    u.step(4.0)
    u.heard_status("cuddle", "finished")
    assert u.step(5.0) == [] and u.in_place == {}  # taken away: no more touches


def test_a_sensor_kind_added_by_config_is_known_to_the_registry_and_its_stimulus_perceived():
    raw = five()
    raw["devices"] = {"thermal": {"sense": "level"}}
    raw["processes"].append(
        {
            "name": "comfort",
            "deficit": "cold",
            "ideal": 100,
            "rate": -0.3,
            "stimulus": "blanket",
            "action": "snuggle",
            "effect": 6,
            "sensor": {"device": "thermal", "below": 0.3, "above": 0.4},
        }
    )
    assert "no sensor service reads a 'thermal' device" in error(raw)
    raw["services"].append(
        {
            "name": "thermal",
            "class": "services.sensors:SensorService",
            "group": "devices",
            "params": {"device": "thermal", "adapter": "hardware_adapters.mock.sensors:MockSensor"},
        }
    )
    spec = RobotSpec.from_mapping(raw)
    assert "thermal" in spec.registry.sensors() and spec.perceived["blanket"].device.sense == "level"
    p = Perception(PerceptionParams(), spec.perceived.values())
    p.reading("thermal", LightReading(level=0.25))
    assert ("blanket", True) in p.step(0.0)[0] and not p.step(0.0)[1]["lights_off"]  # only its own device


def test_the_sensor_service_specialises_the_generic_mock_to_a_configured_kind():
    from minibus.service import ServiceContext
    from services.sensors import SensorService

    raw = robot(devices={"thermal": {"sense": "level"}})
    svc = SensorService(
        ServiceContext.of(
            SensorService,
            RobotSpec.from_mapping(raw),
            "thermal",
            {"device": "thermal", "adapter": "hardware_adapters.mock.sensors:MockSensor"},
        )
    )
    assert svc.adapter.kind == "thermal" and svc.adapter.model is LightReading
    svc.adapter.inject(LightReading(level=0.1))
    assert svc.adapter.poll(1.0) == LightReading(level=0.1, t=1.0)


def test_expressions_and_user_profiles_know_the_fifth_process(tmp_path):
    """a7b92ce: ask_for_caress said a made-up phrase, cuddle was an unknown expression."""
    from minibus.service import ServiceContext
    from services.expression import ExpressionManager
    from services.users.logic import load_profiles

    svc = ExpressionManager(ServiceContext.of(ExpressionManager, RobotSpec.from_mapping(five()), "expression"))
    asked = svc.arbiter.request("ask_for_caress", "cuddle", 60, 5.0, 0.0, {})
    said = [c for c in asked if c.kind == "speaker"]
    assert said and said[0].params["text"] == "I'm lonely, will you cuddle me?"
    svc.arbiter.expire(10.0)  # the request (5 s) is over
    shown = svc.arbiter.request("cuddle", "cuddle", 50, 60.0, 10.0, {})
    assert [(c.kind, c.command) for c in shown] == [("eyes", "show")] and "cuddle" not in svc.arbiter.unknown
    (tmp_path / "ana.yaml").write_text("{user_id: ana, beta: {caress: 2.0}}\n")
    spec = RobotSpec.from_mapping(five())
    profiles = load_profiles(tmp_path, spec.model.stimulus_names, spec.model.users.default_beta)
    assert profiles["ana"].beta == {"broccoli": 1.0, "caress": 2.0, "lights_off": 1.0, "user": 1.0, "water": 1.0}
