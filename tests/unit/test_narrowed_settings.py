"""Each service is given only its own typed, narrowed settings and the vocabulary (issue 8).

Before: every service was handed the whole config (``ctx.config``) and the whole robot spec
(``ctx.spec``) and took what it liked from them. Now a service class says what it takes
(``Service.narrow``: a small frozen settings object of its own), and the supervisor's
children, the in-process runner and ``ServiceContext.of`` hand it that alone.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import pkgutil
from typing import Any

import pytest
from pydantic import BaseModel

import services
from minibus.config import spec as spec_module
from minibus.run.clock import Clock
from minibus.config.runtime import RuntimeConfig, default_config_path, read_yaml
from minibus.errors import ConfigError
from minibus.service import Service, ServiceContext
from minibus.config.spec import RobotSpec

ROBOT = read_yaml(default_config_path())
SOCIAL = {"name": "social", "deficit": "loneliness", "ideal": 100, "rate": -0.3, "stimulus": "caress",
          "action": "cuddle", "effect": 6, "sensor": {"device": "touch", "gesture": "caress"},
          "ask": "I'm lonely, will you cuddle me?"}

#: params of the shipped classes config/robot.yaml does not run
EXTRA_PARAMS: dict[str, dict[str, Any]] = {
    "services.replay:ReplayInputs": {"file": "never-opened.mcap"},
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
    from minibus.run.runner import load_class

    return load_class(path)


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
        elif hasattr(obj, "__dict__") and not callable(obj) and type(obj).__module__.split(".")[0] in (
                "services", "minibus", "hardware_adapters"):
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
    assert {"services.perception:PerceptionService", "services.dopamine:DopamineService",
            "services.homeostasis:HomeostasisService", "services.arbiter:ArbiterService",
            "services.actions:ActionService", "services.users.service:UserProfiles",
            "services.simuser.service:SimulatedUser", "services.expression.service:ExpressionManager",
            "services.sensors.service:SensorService", "services.actuators.service:ActuatorService",
            "services.replay:ReplayInputs", "services.idle_motion.service:IdleMotionManager",
            "minibus.run.clock:Clock"} <= set(classes)
    for path, cls in classes.items():
        assert dataclasses.is_dataclass(cls.Settings), path
        assert cls.Settings.__dataclass_params__.frozen, path
        assert "narrow" not in vars(cls) or cls.Settings is not Service.Settings, f"{path} narrows to nothing"


@pytest.mark.parametrize("raw", [ROBOT, five()], ids=["robot.yaml", "five processes"])
def test_each_service_builds_from_its_narrowed_settings_alone_and_keeps_no_spec(raw, monkeypatch):
    spec = RobotSpec.from_mapping(copy.deepcopy(raw))
    built = []
    for name, cls, params in instances(raw):
        settings = cls.settings_of(spec, name, params)
        built.append((name, cls, params, settings))
    assert len(built) >= 20

    def no_spec(*a, **kw):  # building a service must not go back to the config
        raise AssertionError("a service read the robot spec")

    monkeypatch.setattr(spec_module, "spec_of", no_spec)
    monkeypatch.setattr(RobotSpec, "from_mapping", classmethod(no_spec))
    for name, cls, params, settings in built:
        svc = cls(ServiceContext(name, params=copy.deepcopy(params), settings=settings,
                                 vocabulary=spec.vocabulary, trust=spec.runtime.trust))
        assert isinstance(svc.settings, cls.Settings) and svc.ctx.settings is settings, name
        if dataclasses.fields(settings):
            with pytest.raises(dataclasses.FrozenInstanceError):
                setattr(settings, dataclasses.fields(settings)[0].name, None)
        for obj in reachable(svc):
            assert not isinstance(obj, (RobotSpec, RuntimeConfig)), f"{name} keeps the robot spec"
            assert not (isinstance(obj, dict) and {"processes", "services"} <= set(obj)), \
                f"{name} keeps the raw config"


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

    assert ActionService.settings_of(spec, "cuddle", {"action": "cuddle"}) == \
        ActionService.Settings(action="cuddle", deficit="loneliness", stimulus="caress", effect=6.0)
    assert HomeostasisService.settings_of(spec, "h", {}).deficit_names[-1] == "loneliness"
    arb = ArbiterService.settings_of(spec, "a", {})
    assert arb.actions[-1] == "cuddle" and arb.stimuli[-1] == "caress" and arb.deficits[-1] == "loneliness"
    assert arb.threshold == spec.model.homeostasis.activation_threshold and arb.arbiter == spec.model.arbiter
    assert DopamineService.settings_of(spec, "d", {}).user_stimulus == "user"
    assert UserProfiles.settings_of(spec, "u", {}).stimuli == tuple(sorted(spec.model.stimulus_names))
    assert ExpressionManager.settings_of(spec, "e", {}).asks["caress"] == SOCIAL["ask"]
    per = PerceptionService.settings_of(spec, "p", {})
    assert [p.stimulus for p in per.perceived][-1] == "caress" and per.perceives("touch")
    sim = SimulatedUser.settings_of(spec, "s", {})
    assert sim.actions["caress"] == "cuddle" and sim.senses["caress"].device == "touch"


def test_what_cannot_be_narrowed_is_one_line_naming_the_service():
    from services.actions.service import ActionService
    from services.actuators import ActuatorService

    spec = RobotSpec.from_mapping(copy.deepcopy(ROBOT))
    with pytest.raises(ConfigError, match=r"^service 'dance': unknown action 'dance'; known: sleep, eat"):
        ActionService.settings_of(spec, "dance", {"action": "dance"})
    with pytest.raises(ConfigError, match=r"^service 'arm': unknown actuator kind 'arm'"):
        ActuatorService.settings_of(spec, "arm", {"kind": "arm", "adapter": "x:Y"})
    with pytest.raises(ConfigError, match=r"^service 'h': invalid params"):
        Clock.settings_of(spec, "h", {"steps": 0})


def test_the_runners_hand_each_service_its_settings_only():
    """The in-process runner and a supervisor's child build from the spec once, then narrow."""
    from minibus.config.spec import parse_runtime, vocabulary_of
    from minibus.run.inprocess import InProcess
    from minibus.run.runner import build_service

    raw = five()
    run = InProcess(parse_runtime(raw), raw, vocabulary_of(raw), steps=3)
    robot = run.robots[0]
    assert "cuddle" in {s.name for s in robot.services}
    for svc in [*robot.services, robot.clock]:
        assert isinstance(svc.ctx.settings, type(svc).Settings), svc.name
        assert not any(isinstance(o, RobotSpec) for o in reachable(svc)), svc.name
    child = build_service({"name": "cuddle", "cls": "services.actions:ActionService", "robot_id": "mini",
                           "params": {"action": "cuddle"}, "bus": {}, "config": raw})
    assert child.settings.deficit == "loneliness" and child.deficit == "loneliness"
    assert not any(isinstance(o, RobotSpec) for o in reachable(child))


def test_which_action_is_sleep_is_config_checked_against_the_processes():
    """Before: ``sleep_action`` defaulted to the name ``sleep``, whatever the processes were."""
    from services.idle_motion import IdleMotionManager

    spec = RobotSpec.from_mapping(copy.deepcopy(ROBOT))
    assert IdleMotionManager.settings_of(spec, "idle", {}).sleep_action is None  # no name in code
    shipped = next(s for s in spec.runtime.services if s.name == "idle_motion")
    assert IdleMotionManager.settings_of(spec, "idle_motion", shipped.params).sleep_action == "sleep"
    with pytest.raises(ConfigError, match=r"^service 'idle': sleep_action 'nap' is not an action of the "
                                          r"processes \(sleep, eat, drink, play\)$"):
        IdleMotionManager.settings_of(spec, "idle", {"sleep_action": "nap"})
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
    assert [(c.kind, c.command, c.params) for c in out if c.expression == "sleep"] == [("eyes", "close", {}),
                                                                                ("speaker", "play_sound",
                                                                                 {"sound": "snore", "loop": True})]
    raw["processes"][-1]["expression"] = "hug"
    with pytest.raises(ConfigError, match=r"^config: processes\.social\.expression: an expression definition"):
        RobotSpec.from_mapping(raw)
