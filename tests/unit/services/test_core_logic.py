"""Pure logic of the perception, arbiter and action services, step by step."""

from __future__ import annotations

import numpy as np
import pytest

from minibus.bus.schemas import CameraReading, LightReading, RfidReading, TouchReading
from minibus.config.runtime import default_config_path, read_yaml
from minibus.config.spec import RobotSpec
from minibus.model.config import ModelConfig
from services.actions.logic import Lifecycle
from services.arbiter.logic import ArbiterLogic, ArbiterServiceParams
from services.perception.logic import Perception, PerceptionParams

STIMULI = RobotSpec.load(default_config_path()).perceived.values()  # lights_off, broccoli, water, user


@pytest.fixture(scope="module")
def model() -> ModelConfig:
    return ModelConfig.from_mapping(read_yaml(default_config_path()))


# -- perception -------------------------------------------------------------------------


def test_rfid_tag_is_an_onset_then_an_offset():
    p = Perception(PerceptionParams(), STIMULI)
    p.reading("rfid", RfidReading(tag="broccoli"))
    events, present = p.step(0.0)
    assert events == [("broccoli", True)] and present["broccoli"] and not present["water"]
    assert p.step(1.0) == ([], present)  # no repeated onset
    p.reading("rfid", RfidReading(tag="water"))
    events, present = p.step(2.0)
    assert sorted(events) == [("broccoli", False), ("water", True)]


def test_light_has_hysteresis():
    p = Perception(PerceptionParams(), STIMULI)  # the shipped binding: below 0.2, above 0.3
    levels_and_dark = [(0.5, False), (0.1, True), (0.25, True), (0.29, True), (0.35, False), (0.25, False)]
    for t, (level, dark) in enumerate(levels_and_dark):
        p.reading("photosensor", LightReading(level=level))
        assert p.step(float(t))[1]["lights_off"] is dark, (level, dark)


def test_debounce_ignores_a_blip():
    p = Perception(PerceptionParams(debounce=2.0), STIMULI)
    p.reading("camera", CameraReading(user_present=True, user_id="ana"))
    assert p.step(0.0)[0] == [] and p.step(1.0)[0] == []
    assert p.step(2.0)[0] == [("user", True)]
    p.reading("camera", CameraReading(user_present=False))
    assert p.step(3.0)[0] == []
    p.reading("camera", CameraReading(user_present=True, user_id="ana"))  # back within the window
    assert p.step(4.0)[0] == [] and p.step(6.0)[0] == []


def test_injected_stimulus_overrides_sensors_until_off():
    p = Perception(PerceptionParams(), STIMULI)
    p.inject("water", True)
    assert p.step(0.0)[0] == [("water", True)]
    p.reading("rfid", RfidReading(tag=None))
    assert p.step(1.0)[1]["water"]
    p.inject("water", False)
    assert p.step(2.0)[0] == [("water", False)]


def test_touch_is_signed_feedback():
    p = Perception(PerceptionParams(caress_reward=0.5, hit_reward=2.0), STIMULI)
    assert p.touch("touch", TouchReading(gesture="caress", intensity=4)) == 2.0
    assert p.touch("touch", TouchReading(gesture="hit", intensity=4)) == -8.0


# -- arbiter lifecycle ------------------------------------------------------------------


def decide(arb, t, intensities, deficits, candidates=None, untried=(), anticipation=None, rng=None):
    candidates = list(intensities) if candidates is None else candidates
    return arb.decide(t, intensities, candidates, list(untried), anticipation or {}, deficits, rng)


D = {"fatigue": 10.0, "hunger": 80.0, "thirst": 10.0, "boredom": 10.0}


def test_arbiter_starts_keeps_and_stops(model):
    arb = ArbiterLogic(model, ArbiterServiceParams(explore=False))
    out = decide(arb, 0, {"eat": 2.0}, D)
    assert out.action == "eat" and out.commands == [("eat", "start")] and out.reason == "highest motivation"
    out = decide(arb, 1, {"eat": 2.0, "play": 2.2}, D)  # within the margin: eat keeps the floor
    assert out.action == "eat" and out.commands == []
    out = decide(arb, 2, {"eat": 0.1, "play": 5.0}, D)  # beaten by more than the margin
    assert out.action == "play" and out.commands == [("eat", "stop"), ("play", "start")]


def test_arbiter_pauses_on_lost_stimulus_and_resumes_in_window(model):
    arb = ArbiterLogic(model, ArbiterServiceParams(explore=False, resume_window=10))
    decide(arb, 0, {"eat": 2.0}, D)
    out = decide(arb, 1, {}, D)  # broccoli gone
    assert out.action is None and out.commands == [("eat", "pause")]
    out = decide(arb, 5, {"eat": 2.0}, D)
    assert out.commands == [("eat", "resume")]
    decide(arb, 6, {}, D)
    out = decide(arb, 30, {}, D)  # window over
    assert out.commands == [("eat", "stop")]


def test_arbiter_idles_on_negative_motivation_and_wants_the_best_missing(model):
    arb = ArbiterLogic(model, ArbiterServiceParams(explore=False))
    d = {"fatigue": 10.0, "hunger": 60.0, "thirst": 70.0, "boredom": 90.0}
    out = decide(arb, 0, {"play": -3.0}, d, anticipation={"eat": 2.0, "drink": 1.0, "play": -3.0})
    assert out.action is None and out.reason == "no motivation above 0"
    assert out.wants == "eat"  # best anticipation among missing stimuli; never the aversive play
    out = decide(arb, 1, {}, d, anticipation={"eat": 0.0, "drink": 0.0, "play": 0.0})
    assert out.wants == "play"  # fresh robot: ties go to the larger deficit


def test_arbiter_exploration_is_seeded(model):
    def run(seed):
        arb = ArbiterLogic(model, ArbiterServiceParams(explore=True))
        rng = np.random.default_rng(seed)
        return [
            decide(arb, t, {"eat": 0.0, "drink": 0.0}, D, untried=["eat", "drink"], rng=rng).action for t in range(200)
        ]

    a, b = run(3), run(3)
    assert a == b
    first = next(i for i, x in enumerate(a) if x is not None)  # an untried channel gets explored
    assert a[first] in ("eat", "drink")
    assert set(a[first:]) == {a[first]}  # and, with nothing better, keeps the floor
    assert [run(s)[:40].count(None) for s in range(5)] != [40] * 5


def test_an_action_whose_deficit_reached_0_finishes_instead_of_being_stopped(model):
    """The arbiter used to stop an action on the step its deficit reached 0, so no action
    ever reported ``finished`` (its lifecycle's "deficit reached 0") in a run."""
    arb = ArbiterLogic(model, ArbiterServiceParams(explore=False))
    decide(arb, 0, {"eat": 2.0, "play": 1.0}, D)
    done = dict(D, hunger=0.0, boredom=60.0)
    out = decide(arb, 1, {"eat": 2.0, "play": 1.0}, done, candidates=["play"])
    assert out.action == "play" and out.commands == [("play", "start")]  # no ("eat", "stop")
    lc = Lifecycle()
    lc.command("start")
    assert [lc.step(d) for d in (30.0, 0.0)] == ["running", "finished"]  # what eat then reports
    arb = ArbiterLogic(model, ArbiterServiceParams(explore=False))
    decide(arb, 0, {"eat": 2.0}, D)
    out = decide(arb, 1, {"eat": 2.0}, dict(D, hunger=0.0), candidates=[])
    assert out.action is None and out.commands == []
    arb = ArbiterLogic(model, ArbiterServiceParams(explore=False))
    decide(arb, 0, {"eat": 2.0}, D)
    out = decide(arb, 1, {"eat": 2.0, "play": 9.0}, dict(D, hunger=30.0, boredom=60.0))
    assert out.commands == [("eat", "stop"), ("play", "start")]  # not done yet: stopped


def test_the_oracle_policy_takes_and_asks_for_the_largest_active_deficit(model):
    """The well-being experiment's oracle baseline (arbiter ``policy: largest_deficit``):
    the motivations are ignored, a candidate's deficit decides (with the same hysteresis
    margin), it never explores, and idle it asks for the largest active deficit missing."""
    d = {"fatigue": 30.0, "hunger": 40.0, "thirst": 70.0, "boredom": 90.0}

    def run(seed):
        arb = ArbiterLogic(model, ArbiterServiceParams(policy="largest_deficit"))
        rng = np.random.default_rng(seed)
        # the model prefers eat by far, and drink/play are untried (explorable): no matter
        outs = [decide(arb, t, {"eat": 9.0, "drink": -1.0}, d, untried=["drink", "play"], rng=rng) for t in range(50)]
        return arb, outs

    arb, outs = run(0)
    assert {o.action for o in outs} == {"drink"} and not any(o.explored for o in outs)
    assert outs[0].commands == [("drink", "start")]
    assert [o.action for o in run(1)[1]] == [o.action for o in outs]  # whatever the seed
    # hysteresis: eat's deficit must beat drink's by the margin to take the floor
    close = dict(d, hunger=70.0 + model.arbiter.margin / 2)
    assert decide(arb, 50, {"eat": 0.0, "drink": 0.0}, close).action == "drink"
    far = dict(d, hunger=70.0 + 2 * model.arbiter.margin)
    assert decide(arb, 51, {"eat": 0.0, "drink": 0.0}, far).action == "eat"
    # idle: it wants the largest active deficit whose stimulus is missing, whatever the
    # anticipation says (the model's policy asks for eat here)
    idle = ArbiterLogic(model, ArbiterServiceParams(policy="largest_deficit"))
    antic = {"sleep": 0.0, "eat": 5.0, "drink": 1.0, "play": -2.0}
    out = decide(
        idle,
        0,
        {"sleep": 3.0},
        {"fatigue": 10.0, "hunger": 40.0, "thirst": 70.0, "boredom": 90.0},
        candidates=[],
        anticipation=antic,
    )
    assert out.action is None and out.wants == "play"
    model_policy = ArbiterLogic(model, ArbiterServiceParams(explore=False))
    out = decide(
        model_policy,
        0,
        {"sleep": 3.0},
        {"fatigue": 10.0, "hunger": 40.0, "thirst": 70.0, "boredom": 90.0},
        candidates=[],
        anticipation=antic,
    )
    assert out.wants == "eat"
    with pytest.raises(ValueError):
        ArbiterServiceParams(policy="random")


# -- action lifecycle -------------------------------------------------------------------


def test_action_lifecycle():
    lc = Lifecycle()
    assert lc.step(50) == "idle"
    assert lc.command("resume") is False and lc.ignored == 1
    assert lc.command("start") and lc.step(50) == "running"
    assert lc.command("pause") and lc.step(50) == "paused"
    assert lc.command("resume") and lc.step(50) == "running"
    assert lc.step(0) == "finished" and lc.step(0) == "idle"
    assert lc.command("start") and lc.command("stop") and lc.step(40) == "idle"
    assert lc.steps_run == 2
