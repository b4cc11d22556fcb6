"""The simulated user's policy: requests, seeded delays, taking things away, touches.

Trace of the cooperative run (seed 0; delay drawn at the step after the request)::

    t=0  first step: default world (lights on, rfid empty, camera absent)
    t=0  hears ask_for_broccoli (t=0)   -> due at 0 + U(2, 8)
    t=due                               -> rfid broccoli
    eat running, then eat stopped       -> rfid None
"""

import numpy as np
import pytest

from minibus.config.runtime import REPO_ROOT, default_config_path
from minibus.config.spec import RobotSpec
from minibus.errors import ConfigError
from services.simuser import Scenario, SimUser, load_scenario, senses_of

SPEC = RobotSpec.load(default_config_path())  # the shipped robot: lights_off, broccoli, water, user
ACTIONS = dict(zip(SPEC.model.stimulus_names, SPEC.model.action_names))
SENSES = senses_of(SPEC.perceived.values())


def user(seed=0, **scenario):
    return SimUser(Scenario(**scenario), ACTIONS, np.random.default_rng(seed), SENSES, feedback_device="touch")


def world(cmds):
    return [(c.kind, c.reading.model_dump(exclude={"v", "t"})) for c in cmds]


def test_brings_after_the_seeded_delay_and_takes_it_away_when_the_action_stops():
    u = user(delay_min=2.0, delay_max=8.0)
    u.heard_expression("ask_for_broccoli", 0.0)
    first = u.step(0.0)
    assert world(first) == [
        ("photosensor", {"level": 0.8}),
        ("rfid", {"tag": None}),
        ("camera", {"user_present": False, "user_id": None}),
    ]
    due = u.pending["broccoli"]
    assert due == pytest.approx(np.random.default_rng(0).uniform(2.0, 8.0))
    brought = None
    for t in range(1, 10):
        u.heard_expression("ask_for_broccoli", t - 1.0)  # Mini keeps asking: no second delivery
        cmds = u.step(float(t))
        if cmds:
            assert world(cmds) == [("rfid", {"tag": "broccoli"})]
            brought = t
            break
    assert brought == int(np.ceil(due))
    u.heard_status("eat", "stopped")  # stale: eat has not run with this broccoli yet
    assert u.step(brought + 1.0) == []
    u.heard_status("eat", "running")
    assert u.step(brought + 2.0) == []
    u.heard_status("eat", "finished")
    assert world(u.step(brought + 3.0)) == [("rfid", {"tag": None})]
    assert u.in_place == {} and u.pending == {}


def test_each_device_and_hold_max():
    u = user(delay_min=0.0, delay_max=0.0, hold_max=3.0, user_id="ana", present=False, dark_level=0.05)
    u.step(0.0)
    for name in ("lights_off", "user", "water"):
        u.heard_expression(f"ask_for_{name}", 0.0)
    assert world(u.step(1.0)) == [
        ("photosensor", {"level": 0.05}),
        ("camera", {"user_present": True, "user_id": "ana"}),
        ("rfid", {"tag": "water"}),
    ]
    assert u.step(3.0) == []
    assert sorted(world(u.step(4.0))) == [
        ("camera", {"user_present": False, "user_id": None}),
        ("photosensor", {"level": 0.8}),
        ("rfid", {"tag": None}),
    ]


def test_one_object_on_the_rfid_reader():
    u = user(delay_min=0.0, delay_max=0.0)
    u.step(0.0)
    u.heard_expression("ask_for_broccoli", 0.0)
    u.step(1.0)
    u.heard_expression("ask_for_water", 1.0)
    assert world(u.step(2.0)) == [("rfid", {"tag": "water"})]
    assert sorted(u.in_place) == ["water"]


def test_friendly_caresses_and_unfriendly_hits_only_while_playing():
    for attitude, gesture in (("friendly", "caress"), ("unfriendly", "hit")):
        u = user(seed=5, attitude=attitude, touch_prob=0.5, touch_intensity=(0.5, 1.0))
        u.step(0.0)
        assert u.step(1.0) == []  # not playing
        u.heard_status("play", "running")
        touches = [c.reading for t in range(2, 42) for c in u.step(float(t)) if c.kind == "touch"]
        assert 10 <= len(touches) <= 30
        assert {r.gesture for r in touches} == {gesture}
        assert all(0.5 <= r.intensity <= 1.0 for r in touches)
        u.heard_status("play", "paused")
        assert all(c.kind != "touch" for t in range(42, 60) for c in u.step(float(t)))


def test_absent_user_never_answers_and_unknown_requests_are_ignored():
    u = SimUser(
        load_scenario(REPO_ROOT / "config/scenarios/absent.yaml", set(ACTIONS)),
        ACTIONS,
        np.random.default_rng(0),
        SENSES,
    )
    u.step(0.0)
    u.heard_expression("ask_for_broccoli", 0.0)
    u.heard_expression("ask_for_cake", 0.0)
    u.heard_expression("blink", 0.0)
    assert [c for t in range(1, 100) for c in u.step(float(t))] == []
    assert u.ignored == {"cake"}


def test_same_seed_same_world():
    def trace(seed):
        u = user(seed=seed, touch_prob=0.4)
        out = []
        for t in range(60):
            if t % 10 == 0:
                u.heard_expression("ask_for_water" if t % 20 else "ask_for_user", float(t))
            u.heard_status("play", "running" if 20 <= t < 40 else "idle")
            out += [(t, c.kind, c.reading.model_dump_json()) for c in u.step(float(t))]
        return out

    assert trace(1) == trace(1)
    assert trace(1) != trace(2)


def test_shipped_scenarios_and_invalid_ones(tmp_path):
    for name, attitude in (
        ("cooperative", "friendly"),
        ("unfriendly", "unfriendly"),
        ("absent", "friendly"),
        ("several", "friendly"),
    ):
        assert load_scenario(REPO_ROOT / f"config/scenarios/{name}.yaml", set(ACTIONS)).attitude == attitude
    bad = {
        "a.yaml": "delay_min: 5\ndelay_max: 2\n",
        "b.yaml": "attitude: grumpy\n",
        "c.yaml": "brings: [cake]\n",
        "d.yaml": "colour: red\n",
        "e.yaml": "[unclosed\n",
    }
    for fname, text in bad.items():
        (tmp_path / fname).write_text(text)
        with pytest.raises(ConfigError, match=fname.replace(".", r"\.")):
            load_scenario(tmp_path / fname, set(ACTIONS))
    with pytest.raises(ConfigError, match="does not exist"):
        load_scenario(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="no device brings stimulus 'water'"):
        SimUser(Scenario(), ACTIONS, np.random.default_rng(0), {k: v for k, v in SENSES.items() if k != "water"})


def test_unasked_visits_come_and_go_and_last_while_mini_plays():
    u = user(visit_every=10.0, visit_stay=3.0, user_id="ben", touch_prob=0.0)
    camera = lambda cmds: [c.reading.user_present for c in cmds if c.kind == "camera"]  # noqa: E731
    seen = {t: camera(u.step(float(t))) for t in range(0, 30)}
    assert seen[0] == [False] and seen[10] == [True] and seen[13] == [False]  # came, stayed 3 s, left
    assert seen[20] == [True] and not any(seen[t] for t in (11, 12, 14, 19))
    u2 = user(visit_every=10.0, visit_stay=3.0, touch_prob=0.0)
    for t in range(0, 11):
        u2.step(float(t))
    u2.heard_status("play", "running")
    assert not any(camera(u2.step(float(t))) for t in range(11, 18))  # still there at t = 17
    u2.heard_status("play", "stopped")
    assert camera(u2.step(18.0)) == [False]  # leaves when play ends


def test_a_user_who_shows_several_stimuli_brings_unasked_ones_one_per_device():
    """The well-being experiment's "several" user (scenario ``offer_probability``)."""

    def visit(seed, p):
        u = user(seed=seed, delay_min=20.0, delay_max=40.0, offer_probability=p)
        u.step(0.0)
        u.heard_expression("ask_for_water", 0.0)
        brought = [c for t in range(1, 41) for c in u.step(float(t))]
        return u, brought

    kinds = []
    for seed in range(40):
        u, brought = visit(seed, 0.5)
        # all at once, 20..40 s after the request, the water among them
        assert set(u.in_place) >= {"water"} and len({p.since for p in u.in_place.values()}) == 1
        assert 20.0 <= u.in_place["water"].since <= 40.0
        # one object on the RFID reader: broccoli never comes with water
        assert "broccoli" not in u.in_place
        assert len([c for c in brought if c.kind == "rfid"]) == 1
        kinds.append(tuple(sorted(u.in_place)))
    assert len(set(kinds)) == 4  # water alone, with the lights off, the user, or both
    assert visit(3, 0.5)[0].in_place.keys() == visit(3, 0.5)[0].in_place.keys()  # seeded
    assert all(set(visit(s, 0.0)[0].in_place) == {"water"} for s in range(10))  # the paper's user
    assert all(set(visit(s, 1.0)[0].in_place) == {"water", "lights_off", "user"} for s in range(10))


def test_take_back_all_ends_the_visit_when_an_action_finishes_and_patience_bounds_an_unused_one():
    def shown(take_back):
        u = user(delay_min=0.0, delay_max=0.0, offer_probability=1.0, take_back=take_back, patience=5.0)
        u.step(0.0)
        u.heard_expression("ask_for_broccoli", 0.0)
        u.step(1.0)
        assert set(u.in_place) == {"broccoli", "lights_off", "user"}
        u.heard_status("eat", "running")
        u.step(2.0)
        u.heard_status("eat", "stopped")  # Mini left eat for play
        u.heard_status("play", "running")
        u.step(3.0)
        during = set(u.in_place)
        u.heard_status("play", "finished")  # play's deficit reached 0
        u.step(4.0)
        return during, set(u.in_place)

    assert shown("all") == ({"broccoli", "lights_off", "user"}, set())  # all stay; then the visit is over
    assert shown("each") == ({"lights_off", "user"}, {"lights_off"})  # each goes with its action
    u = user(delay_min=0.0, delay_max=0.0, patience=5.0)
    u.step(0.0)
    u.heard_expression("ask_for_water", 0.0)
    u.step(1.0)
    assert [t for t in range(2, 10) if u.step(float(t))] == [6]  # never used: gone after 5 s
    u.heard_expression("ask_for_water", 10.0)
    u.step(10.0)
    u.heard_status("drink", "running")
    assert not any(u.step(float(t)) for t in range(11, 30))  # used: stays until drink ends
