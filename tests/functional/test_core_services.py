"""The core services over real in-process Zenoh sessions: inputs in, outputs checked.

Each test plays the clock: it publishes the tick of the service's phase and waits for the
acknowledgement, exactly as the lock-step clock would.
"""

from __future__ import annotations

import pytest

from minibus.bus.schemas import (
    ActionCommand,
    ActionStatus,
    Decision,
    Dopamine,
    Expression,
    Feedback,
    HomeostasisState,
    Motivation,
    Perception,
    RfidReading,
    Stimulus,
    Tick,
    TickAck,
    TouchReading,
)
from minibus.config.runtime import default_config_path, read_yaml
from minibus.config.spec import vocabulary_of
from minibus.errors import ModelFileError
from minibus.model import persistence
from minibus.model.config import ModelConfig
from minibus.service import Phase
from minibus.testing import ServiceHarness
from services.actions.service import ActionService
from services.arbiter.service import ArbiterService
from services.dopamine.service import DopamineService
from services.homeostasis.service import HomeostasisService
from services.perception.service import PerceptionService

RAW = read_yaml(default_config_path())
VOCAB = vocabulary_of(RAW)
DEFICITS = ["fatigue", "hunger", "thirst", "boredom"]


def harness(router) -> ServiceHarness:
    return ServiceHarness(router, vocabulary=VOCAB)


async def tick(h: ServiceHarness, acks, step: int, phase: Phase, service: str, mode: str = "sim") -> None:
    """Publish one phase tick and wait for ``service``'s acknowledgement of it."""
    h.tick(Tick(step=step, phase=int(phase), t=float(step), dt=1.0, mode=mode))
    await acks.wait_until(lambda msgs: any(a.step == step and a.service == service for a in msgs), timeout=3.0)


def state(step: int, **deficits: float) -> HomeostasisState:
    d = {"fatigue": 10.0, "hunger": 10.0, "thirst": 10.0, "boredom": 10.0, **deficits}
    return HomeostasisState(
        step=step,
        t=float(step),
        deficits=d,
        before=d,
        wellbeing=100 - sum(d.values()) / 4,
        active=[k for k, v in d.items() if v > 20],
    )


async def test_perception_turns_readings_into_stimuli_frames_and_feedback(router):
    async with harness(router) as h:
        acks = await h.record(h.keys.clock_ack("*"), TickAck)
        stimuli = await h.record(h.keys.stimulus("*"), Stimulus)
        frames = await h.record(h.keys.perception(), Perception)
        feedback = await h.record(h.keys.feedback(), Feedback)
        await h.start(h.service(PerceptionService, "perception", config=RAW))
        await tick(h, acks, 0, Phase.PERCEIVE, "perception")
        h.publish(h.keys.sensor("rfid"), RfidReading(tag="broccoli"))
        h.publish(h.keys.sensor("touch"), TouchReading(gesture="hit", intensity=3))
        ((_, fb),) = await feedback.wait_for(1)
        assert fb.reward == -3.0 and fb.gesture == "hit"
        await tick(h, acks, 1, Phase.PERCEIVE, "perception")
        await frames.wait_for(2)
        assert frames.messages[0].present["broccoli"] is False
        assert frames.messages[1].present == {"lights_off": False, "broccoli": True, "water": False, "user": False}
        onsets = [m for m in stimuli.messages if m.source == "perception"]
        assert [(m.name, m.present, m.step) for m in onsets] == [("broccoli", True, 1)]
        # a tick of another phase does nothing; an injected stimulus shows in the next frame
        h.tick(Tick(step=2, phase=int(Phase.SENSE), t=2.0, dt=1.0, mode="sim"))
        h.publish(h.keys.stimulus("water"), Stimulus(name="water", present=True, source="test"))
        await tick(h, acks, 2, Phase.PERCEIVE, "perception")
        await frames.wait_for(3)
        assert frames.messages[2].present["water"] and frames.messages[2].step == 2


async def test_homeostasis_drifts_and_applies_the_running_action(router):
    async with harness(router) as h:
        acks = await h.record(h.keys.clock_ack("*"), TickAck)
        states = await h.record(h.keys.homeostasis_state(), HomeostasisState)
        await h.start(h.service(HomeostasisService, "homeostasis", {"initial": {"hunger": 50}}, config=RAW))
        await tick(h, acks, 0, Phase.PERCEIVE, "homeostasis")
        h.publish(h.keys.action_status("eat"), ActionStatus(action="eat", state="running", effect={"hunger": 10}))
        await tick(h, acks, 1, Phase.PERCEIVE, "homeostasis")
        h.publish(h.keys.action_status("eat"), ActionStatus(action="eat", state="stopped"))
        await tick(h, acks, 2, Phase.PERCEIVE, "homeostasis")
        h.publish(h.keys.action_status("eat"), ActionStatus(action="eat", state="running", effect={"hunger": 4}))
        await tick(h, acks, 3, Phase.PERCEIVE, "homeostasis")
        s0, s1, s2, s3 = (m for _, m in await states.wait_for(4))
        assert s3.reductions == {"hunger": pytest.approx(4.0)}  # the effect the action reports
        assert s0.deficits["hunger"] == pytest.approx(50.5) and s0.action is None
        assert s1.before["hunger"] == pytest.approx(50.5) and s1.deficits["hunger"] == pytest.approx(40.5)
        assert s1.reductions == {"hunger": pytest.approx(10.0)} and s1.action == "eat"
        assert s2.deficits["hunger"] == pytest.approx(41.0) and s2.reductions == {}
        assert s1.deficits["fatigue"] == pytest.approx(s0.deficits["fatigue"] + 0.2)
        assert s1.wellbeing == pytest.approx(100 - sum(s1.deficits.values()) / 4)


async def test_dopamine_learns_publishes_and_checkpoints(router, tmp_path):
    config = ModelConfig.from_mapping(RAW)
    async with harness(router) as h:
        acks = await h.record(h.keys.clock_ack("*"), TickAck)
        tele = await h.record(h.keys.dopamine("eat"), Dopamine)
        motiv = await h.record(h.keys.motivation(), Motivation)
        svc = h.service(
            DopamineService, "dopamine", {"checkpoint_every": 5}, config=RAW, run={"state_dir": str(tmp_path)}
        )
        await h.start(svc)
        present = {"lights_off": False, "broccoli": True, "water": False, "user": False}
        for step in range(8):
            h.publish(h.keys.perception(), Perception(step=step, t=float(step), present=present))
            s = state(step, hunger=60.0)
            if step == 4:  # eating pays: hunger falls by 10
                s = s.model_copy(update={"reductions": {"hunger": 10.0}, "action": "eat"})
            h.publish(h.keys.homeostasis_state(), s)
            await tick(h, acks, step, Phase.VALUE, "dopamine")
        msgs = [m for _, m in await tele.wait_for(8)]
        assert all(m.live for m in msgs[:4]) and msgs[0].situation == ["hunger"]
        assert msgs[3].dopamine == 0.0 and msgs[4].dopamine > 1.0  # the reward makes dopamine
        assert msgs[4].pleasure == pytest.approx(10 * 0.1 * 1.6)  # Δd·s·γ·β, γ = 1 + 60/100
        last = motiv.messages[-1]
        assert last.candidates == ["eat"] and set(last.intensities) == {"eat"} and last.intensities["eat"] > 0
        assert (tmp_path / "dopamine.npz").exists()  # checkpoint at step 4
    saved = persistence.load(tmp_path / "dopamine.npz", config)
    assert abs(saved.w).sum() > 0  # learned something, saved on stop
    # a new engine resumes from the checkpoint
    async with harness(router) as h:
        svc2 = h.service(DopamineService, "dopamine", config=RAW, run={"state_dir": str(tmp_path)})
        await h.start(svc2)
        assert svc2.resumed_from == str(tmp_path / "dopamine.npz")
        assert (svc2.engine.w == saved.w).all()


async def test_dopamine_refuses_a_corrupt_model(router, tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a model")
    async with harness(router) as h:
        svc = h.service(DopamineService, "dopamine", config=RAW, run={"model": str(bad)})
        with pytest.raises(ModelFileError):
            await svc.on_start()


async def test_arbiter_decides_commands_and_gives_the_floor_back(router):
    async with harness(router) as h:
        acks = await h.record(h.keys.clock_ack("*"), TickAck)
        decisions = await h.record(h.keys.decision(), Decision)
        commands = await h.record(h.keys.action_command("*"), ActionCommand)
        await h.start(h.service(ArbiterService, "arbiter", {"explore": False}, config=RAW))
        d = {"fatigue": 10.0, "hunger": 60.0, "thirst": 10.0, "boredom": 10.0}
        h.publish(
            h.keys.motivation(), Motivation(step=0, t=0, intensities={"eat": 3.0}, candidates=["eat"], deficits=d)
        )
        await tick(h, acks, 0, Phase.VALUE, "arbiter")
        ((_, dec),) = await decisions.wait_for(1)
        assert dec.action == "eat" and dec.intensity == 3.0
        ((_, cmd),) = await commands.wait_for(1)
        assert (cmd.action, cmd.command) == ("eat", "start")
        # eat finishes on its own: the next motivation chooses again from scratch
        h.publish(h.keys.action_status("eat"), ActionStatus(action="eat", state="finished"))
        h.tick(Tick(step=1, phase=int(Phase.VALUE), t=1.0, dt=1.0, mode="sim"))  # its motivation follows its tick
        h.publish(
            h.keys.motivation(), Motivation(step=1, t=1, intensities={"eat": 3.0}, candidates=["eat"], deficits=d)
        )
        await commands.wait_for(2)
        assert commands.messages[1].command == "start"
        # nothing to do: idle, and Mini wants what it anticipates most
        h.tick(Tick(step=2, phase=int(Phase.VALUE), t=2.0, dt=1.0, mode="sim"))
        h.publish(
            h.keys.motivation(),
            Motivation(step=2, t=2, intensities={}, deficits=d, anticipation={"eat": 1.0, "drink": 0.0}),
        )
        await decisions.wait_for(3)
        assert decisions.messages[2].action is None
        assert decisions.messages[2].wants == "eat"  # eat lost its broccoli: paused, and Mini asks again
        assert commands.messages[2].command == "pause"


async def test_action_runs_reports_effect_finishes_and_asks(router):
    async with harness(router) as h:
        acks = await h.record(h.keys.clock_ack("*"), TickAck)
        status = await h.record(h.keys.action_status("eat"), ActionStatus)
        expr = await h.record(h.keys.expression(), Expression)
        await h.start(h.service(ActionService, "eat", {"action": "eat", "ask_every": 3}, config=RAW))
        h.publish(h.keys.homeostasis_state(), state(0, hunger=60))

        async def decide(step: int, **kw) -> None:  # the step of an action is the step's decision
            h.publish(h.keys.decision(), Decision(step=step, t=float(step), **{"action": None, **kw}))
            await acks.wait_until(lambda msgs: any(a.step == step and a.service == "eat" for a in msgs))

        for step in range(4):
            await decide(step, wants="eat")
        asks = [m for m in expr.messages if m.name == "ask_for_broccoli"]
        assert [m.t for m in asks] == [0.0, 3.0]
        h.publish(h.keys.decision(), Decision(step=4, t=4.0, action="eat", preview=True))  # not a step
        h.publish(h.keys.action_command("eat"), ActionCommand(action="eat", command="start"))
        await decide(4, action="eat")
        h.publish(h.keys.homeostasis_state(), state(5, hunger=0))
        await decide(5, action="eat")
        await decide(5, action="eat")  # a decision re-sent for a step already done: acked, not redone
        msgs = [m for _, m in await status.wait_for(3)]  # a status on each change, every step while running
        assert [(m.step, m.state) for m in msgs] == [(0, "idle"), (4, "running"), (5, "finished")]
        await acks.wait_for(7)
        assert [a.step for a in acks.messages] == [0, 1, 2, 3, 4, 5, 5]
        assert msgs[1].effect == {"hunger": 10.0} and msgs[2].effect == {}
        assert any(m.name == "eat" and m.source == "eat" for m in expr.messages)


async def test_dopamine_previews_motivation_on_stimulus_events_in_real_time(router):
    async with harness(router) as h:
        acks = await h.record(h.keys.clock_ack("*"), TickAck)
        motiv = await h.record(h.keys.motivation(), Motivation)
        await h.start(h.service(DopamineService, "dopamine", config=RAW))
        h.publish(h.keys.homeostasis_state(), state(0, hunger=60.0))
        await tick(h, acks, 0, Phase.VALUE, "dopamine", mode="realtime")
        await motiv.wait_for(1)
        h.publish(h.keys.stimulus("broccoli"), Stimulus(name="broccoli", present=True, source="test"))
        h.publish(h.keys.stimulus("broccoli"), Stimulus(name="broccoli", present=True, source="perception"))
        h.publish(h.keys.stimulus("broccoli"), Stimulus(name="broccoli", present=False, source="test"))
        await motiv.wait_for(3)
        step, on, off = motiv.messages[:3]
        assert not step.preview and step.intensities == {}
        assert on.preview and on.candidates == ["eat"] and "eat" in on.intensities  # no repeat for the echo
        assert off.preview and off.candidates == [] and off.intensities == {}
        # in simulation, stimuli wait for the step (determinism): no preview
        await tick(h, acks, 1, Phase.VALUE, "dopamine", mode="sim")
        h.publish(h.keys.stimulus("water"), Stimulus(name="water", present=True, source="test"))
        await tick(h, acks, 2, Phase.VALUE, "dopamine", mode="sim")
        await motiv.wait_for(5)
        assert not any(m.preview for m in motiv.messages[3:])


async def test_dopamine_publishes_the_steps_motivation_before_its_telemetry(router):
    """The arbiter's step (and the VALUE chain) waits for the motivation; the per-action
    dopamine telemetry is for observers, so it goes out after it."""
    from minibus.testing import merged

    async with harness(router) as h:
        acks = await h.record(h.keys.clock_ack("*"), TickAck)
        tele = await h.record(h.keys.dopamine("*"), Dopamine)
        motiv = await h.record(h.keys.motivation(), Motivation)
        await h.start(h.service(DopamineService, "dopamine", config=RAW))
        present = {"lights_off": False, "broccoli": True, "water": False, "user": False}
        for step in range(3):
            h.publish(h.keys.perception(), Perception(step=step, t=float(step), present=present))
            h.publish(h.keys.homeostasis_state(), state(step, hunger=60.0))
            await tick(h, acks, step, Phase.VALUE, "dopamine")
        await tele.wait_for(12)
        order = [(m.step, "motivation" if isinstance(m, Motivation) else "dopamine") for _k, m in merged(motiv, tele)]
        for step in range(3):
            mine = [kind for s, kind in order if s == step]
            assert mine == ["motivation"] + ["dopamine"] * 4, order
