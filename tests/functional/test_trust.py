"""Bounded trust over real Zenoh sessions: the forgeries of issue 10 change nothing.

Each test plays the clock and an attacker on the same router: one forged message (a
step of 1e15, a reward of 1.7e308, an oversized payload, a flood of toggles) and then
the robot's normal traffic, which must still be decided on; the forgery is counted as a
reject in the service's health (what ``minibus list`` shows).
"""

from __future__ import annotations

import asyncio
import json

import numpy as np

from minibus.bus.schemas import (
    ActionCommand,
    Decision,
    Feedback,
    HomeostasisState,
    Motivation,
    Perception,
    Stimulus,
    Tick,
    TickAck,
)
from minibus.config.runtime import default_config_path, read_yaml
from minibus.config.spec import vocabulary_of
from minibus.model import persistence
from minibus.model.config import ModelConfig
from minibus.service import Phase
from minibus.testing import ServiceHarness, routed, sync, wait_until
from services.arbiter.service import ArbiterService
from services.dopamine.service import DopamineService
from services.perception.service import PerceptionService

RAW = read_yaml(default_config_path())
VOCAB = vocabulary_of(RAW)
FAR = 1_000_000_000_000_000
D = {"fatigue": 10.0, "hunger": 60.0, "thirst": 10.0, "boredom": 10.0}


def harness(router) -> ServiceHarness:
    return ServiceHarness(router, vocabulary=VOCAB)


def state(step: int) -> HomeostasisState:
    return HomeostasisState(step=step, t=float(step), deficits=D, before=D, wellbeing=80.0, active=["hunger"])


async def tick(h, acks, step: int, phase: Phase, service: str, mode: str = "sim") -> None:
    h.tick(Tick(step=step, phase=int(phase), t=float(step), dt=1.0, mode=mode))
    await acks.wait_until(lambda msgs: any(a.step == step and a.service == service for a in msgs), timeout=3.0)


async def test_a_forged_far_future_motivation_does_not_stop_decisions(router):
    async with harness(router) as h:
        await h.record(h.keys.clock_ack("*"), TickAck)
        decisions = await h.record(h.keys.decision(), Decision)
        arbiter = h.service(ArbiterService, "arbiter", {"explore": False}, config=RAW)
        await h.start(arbiter)
        h.tick(Tick(step=0, phase=int(Phase.VALUE), t=0.0, dt=1.0, mode="sim"))
        h.publish(
            h.keys.motivation(), Motivation(step=0, t=0, intensities={"eat": 3.0}, candidates=["eat"], deficits=D)
        )
        await decisions.wait_for(1)
        h.publish(h.keys.motivation(), Motivation(step=FAR, t=0, intensities={}, deficits=D))  # the forgery
        for step in (1, 2):
            h.tick(Tick(step=step, phase=int(Phase.VALUE), t=float(step), dt=1.0, mode="sim"))
            h.publish(
                h.keys.motivation(),
                Motivation(step=step, t=step, intensities={"eat": 3.0}, candidates=["eat"], deficits=D),
            )
        await decisions.wait_until(lambda ms: [m.step for m in ms] == [0, 1, 2], what="decisions of steps 0-2")
        assert all(m.action == "eat" for m in decisions.messages)
        assert arbiter.health().rejected == 1 and arbiter.acked_step == 2


async def test_a_forged_far_future_tick_does_not_stop_the_dopamine_engine(router):
    async with harness(router) as h:
        acks = await h.record(h.keys.clock_ack("*"), TickAck)
        motiv = await h.record(h.keys.motivation(), Motivation)
        svc = h.service(DopamineService, "dopamine", config=RAW)
        await h.start(svc)
        h.publish(h.keys.homeostasis_state(), state(0))
        await tick(h, acks, 0, Phase.VALUE, "dopamine")
        h.tick(Tick(step=FAR, phase=int(Phase.VALUE), t=0.0, dt=1.0, mode="sim"))  # on clock/tick/4
        for step in (1, 2):
            h.publish(h.keys.homeostasis_state(), state(step))
            await tick(h, acks, step, Phase.VALUE, "dopamine")
        await motiv.wait_until(lambda ms: [m.step for m in ms] == [0, 1, 2], what="motivations of steps 0-2")
        assert svc.last_step == 2 and svc.health().rejected == 1
        assert FAR not in [a.step for a in acks.messages]


async def test_huge_rewards_are_rejected_and_the_checkpoint_stays_finite(router, tmp_path):
    async with harness(router) as h:
        acks = await h.record(h.keys.clock_ack("*"), TickAck)
        svc = h.service(DopamineService, "dopamine", config=RAW, run={"state_dir": str(tmp_path)})
        await h.start(svc)
        present = {"lights_off": False, "broccoli": False, "water": False, "user": True}
        for step in range(6):
            h.publish(h.keys.perception(), Perception(step=step, t=float(step), present=present))
            h.publish(h.keys.homeostasis_state(), state(step))
            if step in (1, 2, 3):
                h.publish(h.keys.feedback(), Feedback(gesture="caress", reward=1.7e308, step=step))
            await tick(h, acks, step, Phase.VALUE, "dopamine")
        assert svc.health().rejected == 3
        assert np.isfinite(svc.engine.w).all() and np.abs(svc.engine.w).max() == 0.0
    saved = persistence.load(tmp_path / "dopamine.npz", ModelConfig.from_mapping(RAW))
    assert np.isfinite(saved.w).all()


async def test_a_feedback_flood_is_rate_limited_per_source(router):
    async with harness(router) as h:
        acks = await h.record(h.keys.clock_ack("*"), TickAck)
        svc = h.service(DopamineService, "dopamine", config=RAW)
        await h.start(svc)
        h.publish(h.keys.homeostasis_state(), state(0))
        await tick(h, acks, 0, Phase.VALUE, "dopamine")
        for _ in range(500):  # valid, in bounds, from one source within one step
            h.publish(h.keys.feedback(), Feedback(gesture="caress", reward=1.0, step=0, source="intruder"))
        h.publish(h.keys.feedback(), Feedback(gesture="caress", reward=1.0, step=0))  # perception's own
        await tick(h, acks, 1, Phase.VALUE, "dopamine")
        burst = svc.trust.feedback_burst
        assert svc.health().rejected == 500 - burst  # the burst passes, the rest is refused
        assert svc.health().msgs_in >= 501


async def test_an_oversized_payload_is_rejected_before_it_is_decoded(router):
    async with harness(router) as h:
        svc = h.service(PerceptionService, "perception", config=RAW)
        await h.start(svc)
        await routed(h.probe, h.keys.stimulus("water"))  # else the first put can be lost, silently
        valid = json.dumps({"name": "water", "present": True, "source": "test"})
        h.publish_raw(h.keys.stimulus("water"), valid[:-1] + " " * 200_000 + "}")  # valid JSON, 200 kB
        h.publish(h.keys.stimulus("water"), Stimulus(name="water", present=True, source="test"))
        await sync(h.probe)
        await wait_until(
            lambda: svc.health().rejected + svc.health().msgs_in >= 2,
            10,
            "both stimuli taken in",
            seen=lambda: svc.health(),
        )
        assert svc.health().rejected == 1 and svc.health().msgs_in == 1


async def test_stimulus_toggles_do_not_thrash_the_actions(router):
    """2,000 toggles a second made 3,498 pause/resume commands in 10 s: a toggling
    stimulus makes the dopamine engine publish a preview on each change, and the arbiter
    paused and resumed eat on each. Now bounded by ``trust.preview_rate``."""
    async with harness(router) as h:
        await h.record(h.keys.clock_ack("*"), TickAck)
        commands = await h.record(h.keys.action_command("*"), ActionCommand)
        arbiter = h.service(ArbiterService, "arbiter", {"explore": False}, config=RAW)
        await h.start(arbiter)
        h.tick(Tick(step=0, phase=int(Phase.VALUE), t=0.0, dt=1.0, mode="realtime"))
        on = dict(intensities={"eat": 3.0}, candidates=["eat"], deficits=D)
        h.publish(h.keys.motivation(), Motivation(step=0, t=0, **on))
        await commands.wait_until(
            lambda ms: [(m.action, m.command) for m in ms] == [("eat", "start")],
            what="eat started by the step's decision",
        )
        commands.clear()
        loop = asyncio.get_running_loop()
        start = loop.time()
        sent = 0
        while loop.time() - start < 1.0:  # the previews of a stimulus toggling as fast as we can
            for _ in range(50):
                msg = on if sent % 2 else dict(intensities={}, deficits=D)
                h.publish(h.keys.motivation(), Motivation(step=0, t=0.001 * sent, preview=True, **msg))
                sent += 1
            await asyncio.sleep(0.005)  # the pace of the toggles (a rate is under test)
        await sync(h.probe)
        await wait_until(
            lambda: arbiter.health().msgs_in + arbiter.health().dropped >= sent + 2,
            20,
            "every preview taken in by the arbiter",
            seen=lambda: arbiter.health(),
        )
        await asyncio.sleep(0.3)  # its last commands arrive; no more come: an absence takes time
        elapsed = loop.time() - start
        n = len(commands)
        assert {m.command for m in commands.messages} <= {"pause", "resume"}
        assert sent > 1000
        # preview_burst decisions at once, then preview_rate a second, one command each
        allowed = 4 + 2.0 * elapsed + 1  # previews decided on: the burst, then the rate
        assert 1 <= n <= allowed, f"{n} commands for {sent} toggles in {elapsed:.1f} s"
        assert arbiter.health().rejected >= sent - allowed
