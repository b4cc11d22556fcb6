"""A robot (or a fleet) in one process: minibus.run.inprocess over a real Zenoh session.

Each run listens on a free loopback port (multicast scouting off) and closes its session.
"""

from __future__ import annotations

import asyncio

import pytest

from minibus.bus import Bus, BusSettings, open_session
from minibus.bus.schemas import Decision, Tick
from minibus.config.runtime import REPO_ROOT, read_yaml
from minibus.config.spec import RobotSpec, parse_runtime, vocabulary_of
from minibus.run.inprocess import InProcess, robot_ids, robot_seed, simulate
from minibus.testing import TEST_ZENOH, Recorder, free_port, wait_until

ROBOT = read_yaml(REPO_ROOT / "config" / "robot.yaml")
STEPS = 60
QUIET = {"log_level": None}  # logging is global: the tests after these must still see info events


def test_fleet_ids_and_seeds():
    assert robot_ids("mini", 1) == ["mini"]
    assert robot_ids("mini", 3) == ["mini-1", "mini-2", "mini-3"]
    assert robot_seed(5, 0, 1) == 5  # a lone robot keeps the run's seed
    seeds = [robot_seed(5, i, 50) for i in range(50)]
    assert len(set(seeds)) == 50  # every robot its own stream
    assert seeds == [robot_seed(5, i, 50) for i in range(50)]  # and the same one next time


def test_simulate_is_deterministic_and_seeded():
    a = simulate(STEPS, seed=3, **QUIET)
    b = simulate(STEPS, seed=3, **QUIET)
    c = simulate(STEPS, seed=4, **QUIET)
    assert a == b
    assert a["steps"] == a["steps_recorded"] == STEPS and len(a["wellbeing"]) == STEPS
    assert a["wellbeing"] != c["wellbeing"] or a["starts"] != c["starts"]


def test_fleet_robots_never_see_each_other():
    """Each robot of a fleet does exactly what it does alone with its id and seed: a
    message of one reaching another (a perception, a tick, an ack) would change its run."""
    fleet = simulate(STEPS, seed=2, robots=2, **QUIET)
    assert sorted(fleet) == ["mini-1", "mini-2"]
    for index, rid in enumerate(sorted(fleet)):
        alone = simulate(
            STEPS, seed=robot_seed(2, index, 2), overrides=lambda raw, rid=rid: raw.update(robot_id=rid), **QUIET
        )
        assert fleet[rid] == alone, rid
    runs = [fleet[r]["wellbeing"] + [s for _, s in fleet[r]["starts"]] for r in sorted(fleet)]
    assert runs[0] != runs[1]  # own seed streams: two different lives


async def test_in_process_robot_is_observable_from_outside():
    """The one session is a router: a client of another session hears the robot's ticks
    and decisions on the usual keys, under the robot's own prefix only."""
    port = free_port()
    raw = {**ROBOT, "bus": {"mode": "embedded", "endpoint": f"tcp/127.0.0.1:{port}", "zenoh": TEST_ZENOH}}
    runtime = parse_runtime(raw)
    run = InProcess(
        RobotSpec.from_mapping(raw).with_runtime(runtime),
        sim=True,
        steps=400,
        seed=1,
        robots=2,
        run={"state_dir": None, "model": None},
    )
    task = asyncio.create_task(run.run())
    session = None
    try:
        await wait_until(lambda: run.session is not None or task.done(), 10, "the run's session (opened in run())")
        session = open_session(BusSettings(mode="client", connect=[f"tcp/127.0.0.1:{port}"], zenoh=TEST_ZENOH))
        bus = Bus(session, "mini-2", vocabulary_of(raw))
        await bus.start()
        decisions = await Recorder(bus, bus.keys.decision(), Decision).start()
        ticks = await Recorder(bus, "mini/*/clock/tick/*", Tick).start()
        await decisions.wait_for(3, timeout=20)
        await ticks.wait_for(3, timeout=5)
        assert {key.split("/")[1] for key, _ in ticks.items} <= {"mini-1", "mini-2"}
        await bus.close()
    finally:
        run.request_stop()
        assert await asyncio.wait_for(task, 20) in (0, 1)
        if session is not None:
            session.close()
    assert run.session.is_closed()


def test_a_bad_service_class_fails_before_anything_opens():
    raw = {**ROBOT, "services": [{"name": "x", "class": "services.nope:Nothing"}]}
    with pytest.raises(Exception, match="nope"):
        InProcess(RobotSpec.from_mapping(raw), steps=1)
