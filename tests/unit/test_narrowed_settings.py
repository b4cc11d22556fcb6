"""Each service is given only its own typed config and the vocabulary, never the spec.

A service class says what it takes of the robot spec (``Config.from_spec``: a frozen
pydantic model of its own), and the supervisor's children, the in-process runner and
``ServiceContext.of`` hand it that alone.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import pkgutil
from typing import Any

import pytest
from pydantic import BaseModel, ValidationError

import services
from minibus.config import spec as spec_module
from minibus.config.runtime import RuntimeConfig, default_config_path, read_yaml
from minibus.config.spec import RobotSpec
from minibus.errors import ConfigError
from minibus.run.clock import Clock
from minibus.service import Service, ServiceConfig, ServiceContext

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

#: params of the shipped classes config/robot.yaml does not run
EXTRA_PARAMS: dict[str, dict[str, Any]] = {
    "services.replay.service:ReplayInputs": {"file": "never-opened.mcap"},
    "minibus.run.clock:Clock": {"mode": "sim", "steps": 3},
}


def five() -> dict:
    raw = copy.deepcopy(ROBOT)
    raw["processes"] = [*raw["processes"], SOCIAL]
    return raw


def shipped_classes() -> dict[str, type[Service]]:
    """Every Service subclass the project ships: all of services/*, the clock, the view, the demo."""
    for mod in pkgutil.walk_packages(services.__path__, "services."):
        importlib.import_module(mod.name)
    for name in ("minibus.run.clock", "minibus.observe.view", "minibus.testing.demo"):
        importlib.import_module(name)
    out, todo = {}, [Service]
    while todo:
        for sub in todo.pop().__subclasses__():
            todo.append(sub)
            if sub.__module__.split(".")[0] in ("services", "minibus"):
                out[f"{sub.__module__}:{sub.__name__}"] = sub
    return out


def instances(raw: dict) -> list[tuple[str, type[Service], dict[str, Any]]]:
    """(name, class, params) of every service of ``raw`` plus one of each shipped class it lacks."""
    spec = RobotSpec.from_mapping(copy.deepcopy(raw))
    out = [(s.name, _load(s.cls), s.params) for s in spec.runtime.services]
    have = {cls for _, cls, _ in out}
    for path, cls in shipped_classes().items():
        if cls not in have:
            out.append((cls.__name__.lower(), cls, EXTRA_PARAMS.get(path, {})))
    return out


def _load(path: str) -> type[Service]:
    from minibus.config.imports import load_class

    return load_class(path, Service, "service class")


def reachable(root: Any, depth: int = 8):
    """Every object reachable from ``root`` through attributes, fields and containers."""
    seen: set[int] = set()
    todo = [(root, 0)]
    while todo:
        obj, d = todo.pop()
        if id(obj) in seen or d > depth or isinstance(obj, (type, str, bytes, int, float, bool)) or obj is None:
            continue
        seen.add(id(obj))
        yield obj
        if isinstance(obj, dict):
            todo += [(v, d + 1) for v in obj.values()] + [(k, d + 1) for k in obj]
        elif isinstance(obj, (list, tuple, set, frozenset)):
            todo += [(v, d + 1) for v in obj]
        elif isinstance(obj, BaseModel):
            todo += [(getattr(obj, f), d + 1) for f in type(obj).model_fields]
        elif (
            hasattr(obj, "__dict__")
            and not callable(obj)
            and type(obj).__module__.split(".")[0] in ("services", "minibus", "hardware_adapters")
        ):
            todo += [(v, d + 1) for v in vars(obj).values()]
        elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
            todo += [(getattr(obj, f.name), d + 1) for f in dataclasses.fields(obj)]


def test_the_context_has_no_spec_and_no_raw_config():
    """Before: ServiceContext carried ``config`` (the raw dict) and ``spec`` (the whole RobotSpec)."""
    names = {f.name for f in dataclasses.fields(ServiceContext)}
    assert not names & {"config", "robot", "spec"}
    assert not hasattr(ServiceContext, "spec") and not hasattr(ServiceContext("x"), "config")
    with pytest.raises(TypeError):
        ServiceContext("x", config=ROBOT)


def test_every_shipped_service_class_declares_its_settings():
    classes = shipped_classes()
    assert {
        "services.perception.service:PerceptionService",
        "services.dopamine.service:DopamineService",
        "services.homeostasis.service:HomeostasisService",
        "services.arbiter.service:ArbiterService",
        "services.actions.service:ActionService",
        "services.users.service:UserProfiles",
        "services.simuser.service:SimulatedUser",
        "services.expression.service:ExpressionManager",
        "services.sensors.service:SensorService",
        "services.actuators.service:ActuatorService",
        "services.replay.service:ReplayInputs",
        "services.idle_motion.service:IdleMotionManager",
        "minibus.run.clock:Clock",
    } <= set(classes)
    for path, cls in classes.items():
        assert issubclass(cls.Config, ServiceConfig), path
        assert cls.Config.model_config["frozen"], path
        assert "from_spec" not in vars(cls.Config) or cls.Config is not ServiceConfig, f"{path} takes nothing"


@pytest.mark.parametrize("raw", [ROBOT, five()], ids=["robot.yaml", "five processes"])
def test_each_service_builds_from_its_narrowed_settings_alone_and_keeps_no_spec(raw, monkeypatch):
    spec = RobotSpec.from_mapping(copy.deepcopy(raw))
    built = []
    for name, cls, params in instances(raw):
        settings = cls.configure(spec, name, params)
        built.append((name, cls, params, settings))
    assert len(built) >= 20

    def no_spec(*a, **kw):  # building a service must not go back to the config
        raise AssertionError("a service read the robot spec")

    monkeypatch.setattr(spec_module, "spec_of", no_spec)
    monkeypatch.setattr(RobotSpec, "from_mapping", classmethod(no_spec))
    for name, cls, _params, settings in built:
        svc = cls(ServiceContext(name, settings=settings, vocabulary=spec.vocabulary, trust=spec.runtime.trust))
        assert isinstance(svc.config, cls.Config) and svc.ctx.settings is settings and svc.config is settings, name
        if type(settings).model_fields:
            with pytest.raises(ValidationError, match="frozen"):
                setattr(settings, next(iter(type(settings).model_fields)), None)
        for obj in reachable(svc):
            assert not isinstance(obj, (RobotSpec, RuntimeConfig)), f"{name} keeps the robot spec"
            assert not (isinstance(obj, dict) and {"processes", "services"} <= set(obj)), f"{name} keeps the raw config"


def test_the_five_processes_reach_each_service_through_its_own_settings():
    spec = RobotSpec.from_mapping(five())
    from services.actions.service import ActionService
    from services.arbiter.service import ArbiterService
    from services.dopamine.service import DopamineService
    from services.expression import ExpressionManager
    from services.homeostasis.service import HomeostasisService
    from services.perception.service import PerceptionService
    from services.simuser import SimulatedUser
    from services.users import UserProfiles

    act = ActionService.configure(spec, "cuddle", {"action": "cuddle"})
    assert (act.action, act.deficit, act.stimulus, act.effect) == ("cuddle", "loneliness", "caress", 6.0)
    assert HomeostasisService.configure(spec, "h", {}).settings.deficit_names[-1] == "loneliness"
    arb = ArbiterService.configure(spec, "a", {}).settings
    assert arb.actions[-1] == "cuddle" and arb.stimuli[-1] == "caress" and arb.deficits[-1] == "loneliness"
    assert arb.threshold == spec.model.homeostasis.activation_threshold and arb.arbiter == spec.model.arbiter
    assert DopamineService.configure(spec, "d", {}).user_stimulus == "user"
    assert UserProfiles.configure(spec, "u", {}).stimuli == tuple(sorted(spec.model.stimulus_names))
    assert ExpressionManager.configure(spec, "e", {}).asks["caress"] == SOCIAL["ask"]
    per = PerceptionService.configure(spec, "p", {})
    assert [p.stimulus for p in per.perceived][-1] == "caress" and per.perceives("touch")
    sim = SimulatedUser.configure(spec, "s", {})
    assert sim.actions["caress"] == "cuddle" and sim.senses["caress"].device == "touch"


def test_what_cannot_be_narrowed_is_one_line_naming_the_service():
    from services.actions.service import ActionService
    from services.actuators import ActuatorService

    spec = RobotSpec.from_mapping(copy.deepcopy(ROBOT))
    with pytest.raises(ConfigError, match=r"^service 'dance': unknown action 'dance'; known: sleep, eat"):
        ActionService.configure(spec, "dance", {"action": "dance"})
    with pytest.raises(ConfigError, match=r"^service 'arm': unknown actuator kind 'arm'"):
        ActuatorService.configure(spec, "arm", {"kind": "arm", "adapter": "x:Y"})
    with pytest.raises(ConfigError, match=r"^service 'h': invalid params"):
        Clock.configure(spec, "h", {"steps": 0})


def test_the_runners_hand_each_service_its_settings_only():
    """The in-process runner and a supervisor's child build from the spec once, then narrow."""
    from minibus.run.inprocess import InProcess
    from minibus.run.runner import build_service

    raw = five()
    run = InProcess(RobotSpec.from_mapping(raw), steps=3)
    robot = run.robots[0]
    assert "cuddle" in {s.name for s in robot.services}
    for svc in [*robot.services, robot.clock]:
        assert isinstance(svc.ctx.settings, type(svc).Config), svc.name
        assert not any(isinstance(o, RobotSpec) for o in reachable(svc)), svc.name
    child = build_service(
        {
            "name": "cuddle",
            "cls": "services.actions:ActionService",
            "robot_id": "mini",
            "params": {"action": "cuddle"},
            "bus": {},
            "spec": RobotSpec.from_mapping(raw),
        }
    )
    assert child.config.deficit == "loneliness" and child.deficit == "loneliness"
    assert not any(isinstance(o, RobotSpec) for o in reachable(child))


def test_which_action_is_sleep_is_config_checked_against_the_processes():
    """Before: ``sleep_action`` defaulted to the name ``sleep``, whatever the processes were."""
    from services.idle_motion import IdleMotionManager

    spec = RobotSpec.from_mapping(copy.deepcopy(ROBOT))
    assert IdleMotionManager.configure(spec, "idle", {}).sleep_action is None  # no name in code
    shipped = next(s for s in spec.runtime.services if s.name == "idle_motion")
    assert IdleMotionManager.configure(spec, "idle_motion", shipped.params).sleep_action == "sleep"
    with pytest.raises(
        ConfigError,
        match=r"^service 'idle': sleep_action 'nap' is not an action of the "
        r"processes \(sleep, eat, drink, play\)$",
    ):
        IdleMotionManager.configure(spec, "idle", {"sleep_action": "nap"})
    svc = IdleMotionManager(ServiceContext.of(IdleMotionManager, spec, "idle"))
    svc.state = type("State", (), {"action": "sleep"})()
    assert not svc.sleeping  # with no sleep_action, Mini never sleeps


def test_the_actions_expressions_and_the_phrases_come_from_the_processes():
    """Before: the expression manager's code named sleep/eat/drink/play and the four stimuli."""
    from services.expression import ExpressionManager
    from services.expression.logic import DEFAULT_DEFINITIONS, DEFAULT_PHRASES

    spec = RobotSpec.from_mapping(copy.deepcopy(ROBOT))
    assert not set(DEFAULT_DEFINITIONS) & set(spec.model.action_names)
    assert not set(DEFAULT_PHRASES) & set(spec.model.stimulus_names)
    raw = five()
    raw["processes"][-1]["expression"] = {"priority": 55, "commands": {"motors": {"command": "hug"}}}
    spec = RobotSpec.from_mapping(raw)
    svc = ExpressionManager(ServiceContext.of(ExpressionManager, spec, "expression"))
    out = svc.arbiter.request("cuddle", "cuddle", 0, 5.0, 0.0, {})
    assert [(c.kind, c.command) for c in out] == [("motors", "hug")]
    out = svc.arbiter.request("sleep", "sleep", 0, 5.0, 10.0, {})  # the shipped process's expression
    assert [(c.kind, c.command, c.params) for c in out if c.expression == "sleep"] == [
        ("eyes", "close", {}),
        ("speaker", "play_sound", {"sound": "snore", "loop": True}),
    ]
    raw["processes"][-1]["expression"] = "hug"
    with pytest.raises(ConfigError, match=r"^config: processes\.social\.expression: an expression definition"):
        RobotSpec.from_mapping(raw)
