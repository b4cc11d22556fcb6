"""The HRI services over real in-process Zenoh sessions: expression manager, idle motion,
user profiles and the simulated user, each run with the harness and driven by ticks.

Simulated user, cooperative scenario (delays 2..8 s, dt = 1 s)::

    step 0  WORLD tick  -> mock/photosensor 0.8, mock/rfid None, mock/camera absent
            (ACT of step 0: eat asks) expression ask_for_broccoli t=0
    step k  WORLD tick, k = ceil(delay)  -> mock/rfid broccoli
            action/eat/status running, then finished
    next    WORLD tick  -> mock/rfid None
"""

import math

import numpy as np
import yaml

from minibus.bus.schemas import (
    ActionStatus,
    ActuatorCommand,
    CameraReading,
    Decision,
    Expression,
    HomeostasisState,
    RfidReading,
    Tick,
    TickAck,
    TouchReading,
    UserProfile,
    Vocabulary,
)
from minibus.config.runtime import REPO_ROOT, default_config_path, read_yaml
from minibus.service import Phase
from minibus.testing import ServiceHarness, wait_until
from services.expression import ExpressionManager
from services.idle_motion import IdleMotionManager
from services.simuser import SimulatedUser
from services.users import UserProfiles

ROBOT = read_yaml(default_config_path())  # the shipped robot: lights_off, broccoli, water, user
PROCESSES = ROBOT["processes"]
VOCAB = Vocabulary(
    stimuli=frozenset(p["stimulus"] for p in PROCESSES),
    actions=frozenset(p["action"] for p in PROCESSES),
    processes=frozenset(p[k] for p in PROCESSES for k in ("name", "deficit")),
)


async def delivered(predicate, timeout=2.0):
    """Wait until the service under test has handled an input (``predicate()`` true).

    The bus keeps arrival order across keys (Zenoh callbacks run inline), but waiting
    for the input before ticking makes each test's precondition explicit.
    """
    await wait_until(predicate, timeout, "the input delivered to the service under test", interval=0.002)


async def tick(h, acks, step, phase, t=None):
    """Publish one phase tick and wait for the service's acknowledgement of it."""
    n = len(acks)
    h.tick(Tick(step=step, phase=phase, t=float(step if t is None else t), dt=1.0, mode="sim"))
    await acks.wait_for(n + 1)
    assert acks.messages[-1].step == step


async def tick_unstepped(h, svc, step, phase):
    """Publish one phase tick to a service the clock does not wait for; wait until it took it."""
    h.tick(Tick(step=step, phase=phase, t=float(step), dt=1.0, mode="sim"))
    await delivered(lambda: svc.last_step == step)


def state(step, deficits, action=None):
    wb = 100 - sum(deficits.values()) / len(deficits)
    return HomeostasisState(step=step, t=float(step), deficits=deficits, wellbeing=wb, action=action)


async def test_expression_manager_drives_actuators_by_priority_and_expires(router):
    async with ServiceHarness(router, vocabulary=VOCAB) as h:
        cmds = await h.record(h.keys.actuator("*"), ActuatorCommand)
        await h.start(h.service(ExpressionManager, "expression", config=ROBOT))
        h.publish(h.keys.expression(), Expression(name="ask_for_broccoli", source="eat", duration=3.0, t=0.0))
        h.publish(h.keys.expression(), Expression(name="blink", source="idle_motion", priority=1, t=1.0))  # dropped
        h.publish(h.keys.expression(), Expression(name="eat", source="eat", duration=2.0, t=1.0))
        await cmds.wait_for(4)
        h.tick(Tick(step=3, phase=Phase.EXPRESS, t=3.0, dt=1.0, mode="sim"))
        await cmds.wait_for(6)
        assert [(k.rsplit("/", 1)[1], m.command, m.expression) for k, m in cmds.items] == [
            ("speaker", "say", "ask_for_broccoli"),
            ("eyes", "look", "ask_for_broccoli"),
            ("speaker", "play_sound", "eat"),
            ("eyes", "show", "eat"),
            ("eyes", "open", None),
            ("speaker", "silence", None),
        ]
        assert cmds.messages[0].params == {"text": "I'm hungry, can I have some broccoli?"}
        assert cmds.messages[2].params["sound"] == "chewing" and cmds.messages[-1].t == 3.0


async def test_idle_motion_blinks_breathes_by_state_and_not_while_sleeping(router):
    async with ServiceHarness(router, vocabulary=VOCAB) as h:
        exprs = await h.record(h.keys.expression(), Expression)
        svc = h.service(
            IdleMotionManager,
            "idle_motion",
            {"blink_period": 3.0, "blink_jitter": 0.0, "breathe_duration": 100.0, "sleep_action": "sleep"},
            config=ROBOT,
            seed=7,
        )
        await h.start(svc)
        calm = {"fatigue": 5.0, "hunger": 5.0, "thirst": 5.0, "boredom": 5.0}
        h.publish(h.keys.homeostasis_state(), state(0, calm))
        await delivered(lambda: svc.state is not None)
        for step in range(7):
            await tick_unstepped(h, svc, step, Phase.EXPRESS)
        h.publish(h.keys.decision(), Decision(step=7, t=7.0, action="sleep"))
        h.publish(h.keys.homeostasis_state(), state(7, calm, "sleep"))
        await delivered(lambda: svc.state.step == 7 and svc.decision is not None)
        for step in range(7, 14):
            await tick_unstepped(h, svc, step, Phase.EXPRESS)
        h.publish(h.keys.decision(), Decision(step=14, t=14.0, action=None))
        h.publish(h.keys.homeostasis_state(), state(14, {**calm, "hunger": 95.0}))
        await delivered(lambda: svc.state.step == 14 and svc.decision.step == 14)
        for step in range(14, 18):
            await tick_unstepped(h, svc, step, Phase.EXPRESS)
        # outputs and acks travel on different keys: wait for the outputs themselves
        await exprs.wait_until(
            lambda ms: (
                any(m.name == "blink" and m.t == 17.0 for m in ms)
                and any(m.name == "breathe" and m.t == 14.0 for m in ms)
            )
        )
        seen = [(m.t, m.name, m.params.get("rate")) for m in exprs.messages]
        assert [t for t, name, _ in seen if name == "blink"] == [3.0, 6.0, 17.0]
        assert [(t, rate) for t, name, rate in seen if name == "breathe"] == [(0.0, 0.22), (7.0, 0.12), (14.0, 0.48)]
        assert {(m.source, m.priority) for m in exprs.messages} == {("idle_motion", 1)}


async def test_user_profiles_published_on_start_and_on_a_user_change_only(router):
    async with ServiceHarness(router, vocabulary=VOCAB) as h:
        acks = await h.record(h.keys.clock_ack("users"), TickAck)
        profiles = await h.record(h.keys.user_profile(), UserProfile)
        svc = h.service(UserProfiles, "users", config={**ROBOT, "users": {"default_beta": 0.9}})
        await h.start(svc)
        await profiles.wait_for(1)
        readings = {
            1: CameraReading(user_present=True, user_id="ana"),
            3: CameraReading(user_present=True, user_id="zoe"),
            4: CameraReading(user_present=False),
        }
        for step in range(6):
            if step in readings:
                h.publish(h.keys.sensor("camera"), readings[step])
                await delivered(lambda: svc.camera == readings[step])
            await tick(h, acks, step, Phase.PERCEIVE)
        await profiles.wait_until(lambda ms: any(m.t == 4.0 for m in ms))
        assert [(m.t, m.user_id, m.beta.get("broccoli")) for m in profiles.messages] == [
            (0.0, None, None),
            (1.0, "ana", 1.5),
            (3.0, "zoe", 0.9),
            (4.0, None, None),
        ]
        assert profiles.messages[-1].beta == {}


async def test_simulated_user_brings_broccoli_after_the_delay_and_takes_it_away(router):
    async with ServiceHarness(router, vocabulary=VOCAB) as h:
        acks = await h.record(h.keys.clock_ack("simuser"), TickAck)
        rfid = await h.record(h.keys.mock("rfid"), RfidReading)
        svc = h.service(
            SimulatedUser, "simuser", {"scenario": "config/scenarios/cooperative.yaml"}, config=ROBOT, seed=11
        )
        expected = math.ceil(svc.rng("world").uniform(2.0, 8.0))  # the service's first draw
        await h.start(svc)
        await tick(h, acks, 0, Phase.WORLD)
        h.publish(h.keys.expression(), Expression(name="ask_for_broccoli", source="eat", t=0.0))
        await delivered(lambda: "broccoli" in svc.user.requests)
        assert 2 <= expected <= 8
        for step in range(1, expected + 1):
            await tick(h, acks, step, Phase.WORLD)
        await rfid.wait_until(lambda ms: any(m.tag == "broccoli" for m in ms))
        assert [(m.tag, m.t) for m in rfid.messages] == [(None, 0.0), ("broccoli", float(expected))]
        for state_ in ("running", "running", "finished"):
            h.publish(h.keys.action_status("eat"), ActionStatus(action="eat", state=state_, step=step))
            await delivered(lambda: svc.user.status.get("eat") == state_)
            step += 1
            await tick(h, acks, step, Phase.WORLD)
        await rfid.wait_for(3)
        assert [(m.tag, m.t) for m in rfid.messages] == [
            (None, 0.0),
            ("broccoli", float(expected)),
            (None, float(step)),
        ]


async def test_unfriendly_user_hits_mini_while_it_plays(router):
    async with ServiceHarness(router, vocabulary=VOCAB) as h:
        acks = await h.record(h.keys.clock_ack("simuser"), TickAck)
        touch = await h.record(h.keys.mock("touch"), TouchReading)
        cam = await h.record(h.keys.mock("camera"), CameraReading)
        svc = h.service(
            SimulatedUser, "simuser", {"scenario": "config/scenarios/unfriendly.yaml"}, config=ROBOT, seed=3
        )
        await h.start(svc)
        await tick(h, acks, 0, Phase.WORLD)
        assert touch.messages == []
        h.publish(h.keys.action_status("play"), ActionStatus(action="play", state="running"))
        await delivered(lambda: svc.user.status.get("play") == "running")
        for step in range(1, 21):
            await tick(h, acks, step, Phase.WORLD)
        await touch.wait_until(lambda ms: len(ms) >= 3)  # touch_prob 0.5 over 20 steps
        assert {m.gesture for m in touch.messages} == {"hit"}
        lo, hi = yaml.safe_load((REPO_ROOT / "config/scenarios/unfriendly.yaml").read_text())["touch_intensity"]
        assert all(lo <= m.intensity <= hi for m in touch.messages)
        assert cam.messages[0] == CameraReading(user_present=False, t=0.0)
        assert np.all(np.diff([m.t for m in touch.messages]) > 0) and touch.messages[0].t >= 1.0
