"""The robot end to end: `minibus up` with the real config in subprocesses, poked and
watched through the CLI, as a user would.

Real-time tests run fast ticks (0.05-0.2 s); simulation tests are lock-stepped and
seeded, so what they assert is reproducible.
"""

from __future__ import annotations

import copy
import json
import os
import shutil
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
import zenoh

from minibus.bus import BusSettings, open_session, waiting
from minibus.bus.keys import Keys
from minibus.config.runtime import REPO_ROOT, read_yaml
from minibus.model import persistence
from minibus.model.config import ModelConfig

ROBOT = read_yaml(REPO_ROOT / "config" / "robot.yaml")
SERVICES = [s["name"] for s in ROBOT["services"]]


def robot(
    *,
    simuser: dict | None | bool = True,
    initial: dict | None = None,
    dopamine: dict | None = None,
    only_boredom_drifts: bool = False,
) -> dict:
    """The default robot config with a few changes."""
    raw = copy.deepcopy(ROBOT)
    raw["supervisor"].update(health_period=0.2, backoff_initial=0.1)
    for s in raw["services"]:
        if s["name"] == "simuser":
            if simuser is False:
                s["enabled"] = False
            elif isinstance(simuser, dict):
                s["params"] = simuser
        if s["name"] == "homeostasis" and initial:
            s["params"] = {"initial": initial}
        if s["name"] == "dopamine" and dopamine:
            s["params"] = {**s.get("params", {}), **dopamine}
    if only_boredom_drifts:
        for p in raw["processes"]:
            if p["deficit"] != "boredom":
                p["rate"] = 0.0
    return raw


def scenario(tmp_path: Path, name: str, **changes) -> dict:
    sc = {**yaml.safe_load((REPO_ROOT / "config" / "scenarios" / f"{name}.yaml").read_text()), **changes}
    path = tmp_path / f"{name}-test.yaml"
    path.write_text(yaml.safe_dump(sc))
    return {"scenario": str(path)}


def json_lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.startswith("{")]


def sim(cli, *args: str, timeout: float = 120) -> dict:
    out = cli.tmp_path / f"summary-{time.monotonic_ns()}.json"
    res = cli.run("up", "--sim", *args, "--summary-json", str(out), timeout=timeout)
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(out.read_text())


# -- poke and watch -----------------------------------------------------------------------


def test_hungry_robot_eats_the_broccoli_it_is_shown(cli_factory, tmp_path):
    cli = cli_factory(robot(simuser=False, initial={"hunger": 80, "thirst": 5, "fatigue": 5, "boredom": 5}))
    cli.up("--tick", "0.2", "--state", str(tmp_path / "state"))
    cli.wait_for(lambda: set(SERVICES) - {"simuser"} <= set(cli.services()), 30, "every service alive")
    states = cli.start("echo", "homeostasis", "--json", "--timeout", "60")
    eat = cli.start("echo", "decision", "--where", "action=eat", "--json", "--count", "1", "--timeout", "40")
    for echo in (states, eat):  # both subscribed (the line comes after a round trip to the router)
        cli.wait_for(lambda: "listening" in echo.err_path.read_text(), 30, "echo listening")
    pub = cli.run("pub", "sensor", "rfid", "broccoli")
    assert pub.returncode == 0, pub.stderr
    out, err = cli.finish(eat, timeout=50)
    assert eat.returncode == 0, err
    (decision,) = json_lines(out)
    assert decision["action"] == "eat"
    time.sleep(2.5)  # eating takes 8 steps of 0.2 s at -10 hunger a step
    states.send_signal(signal.SIGINT)
    out, _ = cli.finish(states, timeout=10)
    hunger = [s["deficits"]["hunger"] for s in json_lines(out)]
    drops = [a - b for a, b in zip(hunger, hunger[1:])]
    assert max(hunger) >= 79 and min(hunger) <= 10, hunger
    assert sum(1 for d in drops if d == pytest.approx(10.0)) >= 5  # the eat effect, step after step
    assert any(s["action"] == "eat" and s["reductions"] for s in json_lines(out))


def test_killed_dopamine_engine_restarts_from_its_last_checkpoint(cli_factory, tmp_path):
    state = tmp_path / "state"
    cli = cli_factory(robot(dopamine={"checkpoint_every": 20}))
    sup = cli.up("--tick", "0.05", "--state", str(state))
    ckpt = state / "dopamine.npz"
    config = ModelConfig.from_mapping(ROBOT)

    def learned() -> float:
        try:
            return float(np.abs(persistence.load(ckpt, config).w).sum()) if ckpt.exists() else 0.0
        except Exception:  # noqa: BLE001 - being replaced right now
            return 0.0

    cli.wait_for(lambda: learned() > 0, 60, "a checkpoint with something learned", interval=0.5)
    pid = cli.services()["dopamine"]["pid"]
    os.kill(pid, signal.SIGSTOP)  # frozen: no checkpoint can be written between copy and kill
    shutil.copy(ckpt, tmp_path / "at-kill.npz")
    os.kill(pid, signal.SIGKILL)
    at_kill = float(np.abs(persistence.load(tmp_path / "at-kill.npz", config).w).sum())
    new = cli.wait_for(
        lambda: (d := cli.services().get("dopamine")) and d.get("pid") not in (None, pid) and d,
        30,
        "dopamine restarted",
    )
    assert new["restarts"] == 1
    cli.wait_for(lambda: cli.services().get("dopamine", {}).get("msgs_out", 0) > 20, 20, "dopamine publishing")
    sup.send_signal(signal.SIGINT)
    _, err = cli.finish(sup, timeout=30)
    assert sup.returncode == 0
    loads = [line for line in err.splitlines() if "model_loaded" in line]
    assert len(loads) == 1 and "resumed=True" in loads[0], loads
    assert f"w_sum={round(at_kill, 6)}" in loads[0]  # exactly the weights of the last checkpoint
    assert learned() > 0  # and it saved what it learned on the way out


# -- the paper's behaviours, lock-stepped -------------------------------------------------


def test_unfriendly_user_is_declined_and_friendly_one_is_played_with(cli_factory, tmp_path):
    common = dict(initial={"boredom": 60, "hunger": 0, "thirst": 0, "fatigue": 0}, only_boredom_drifts=True)
    hostile = sim(
        cli_factory(robot(simuser=scenario(tmp_path, "unfriendly"), **common)), "--steps", "600", "--seed", "1"
    )
    friendly = sim(
        cli_factory(robot(simuser=scenario(tmp_path, "cooperative", visit_every=60.0, visit_stay=20.0), **common)),
        "--steps",
        "600",
        "--seed",
        "1",
    )

    def after(summary, step):
        onsets = [o["dopamine"] for o in summary["onsets"] if o["stimulus"] == "user" and o["step"] >= step]
        plays = [s for s, a in summary["starts"] if a == "play" and s >= step]
        return onsets, plays

    assert hostile["feedback"]["total"] < 0 < friendly["feedback"]["total"]
    onsets, plays = after(hostile, 150)
    assert len(onsets) >= 5 and all(d < 0 for d in onsets if d != 0)  # the user now predicts pain
    assert sum(d < -1 for d in onsets) >= 4
    assert plays == []  # and Mini declines to play with them
    assert hostile["decisions"]["idle"] > 550
    onsets, plays = after(friendly, 150)
    assert sum(d > 1 for d in onsets) >= 4 and all(d >= 0 for d in onsets)
    assert len(plays) >= 4  # the friendly user keeps being played with


def test_trained_robot_keeps_its_wellbeing_high_and_runs_are_reproducible(cli_factory, tmp_path):
    cli = cli_factory(robot())
    model = tmp_path / "model.npz"
    res = cli.run("train", "--rounds", "1000", "--seed", "1", "--out", str(model), timeout=120)
    assert res.returncode == 0, res.stderr
    first = sim(cli, "--steps", "300", "--seed", "0", "--model", str(model))
    second = sim(cli, "--steps", "300", "--seed", "0", "--model", str(model))
    assert first == second  # same seed, same run, bit for bit
    assert first["initial_wellbeing"] == pytest.approx(49.6, abs=0.5)
    assert first["mean_wellbeing_60_300"] >= 88.0  # the paper: "around 90"
    assert set(first["actions"]) == {"sleep", "eat", "drink", "play"}
    png = tmp_path / "run.png"
    other = sim(cli, "--steps", "300", "--seed", "5", "--model", str(model), "--plot", str(png))
    assert other["wellbeing"] != first["wellbeing"]  # the seed matters
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(other["running"]) == 300 and set(other["deficits"]) == {"fatigue", "hunger", "thirst", "boredom"}


# -- bad input ---------------------------------------------------------------------------

GARBAGE = [
    b"garbage",
    b"",
    b"{}",
    b"[1, 2, 3]",
    b"\xff\xfe\x00",
    b'{"v": 99}',
    b"null",
    b'{"v": 1, "step": -5, "t": -1, "level": 7, "intensity": "NaN", "deficits": {"hunger": 250}}',
    b'{"v": 1, "name": "pizza", "present": true, "action": "dance", "tag": "../../etc"}',
]


def garbage_keys(robot_id: str) -> list[str]:
    k = Keys(robot_id)
    procs = ROBOT["processes"]
    stimuli = [p["stimulus"] for p in procs] + ["pizza"]
    actions = [p["action"] for p in procs] + ["dance"]
    devices = ["photosensor", "rfid", "camera", "touch"]
    keys = [
        k.perception(),
        k.feedback(),
        k.homeostasis_state(),
        k.motivation(),
        k.decision(),
        k.expression(),
        k.user_profile(),
    ]
    keys += [k.sensor(d) for d in devices] + [k.mock(d) for d in devices]
    keys += [k.stimulus(s) for s in stimuli] + [k.clock_tick(p) for p in range(8)]
    keys += [k.clock_ack(s) for s in SERVICES] + [k.dopamine(a) for a in actions]
    keys += [k.action_command(a) for a in actions] + [k.action_status(a) for a in actions]
    keys += [k.actuator(a) for a in ("leds", "eyes", "speaker", "motors")]
    return keys


class Sprayer(threading.Thread):
    """Publishes garbage on every key the robot listens to, until stopped (bounded)."""

    def __init__(self, endpoint: str, robot_id: str, rounds: int = 40, pause: float = 0.03) -> None:
        super().__init__(daemon=True)
        self.endpoint, self.robot_id, self.rounds, self.pause = endpoint, robot_id, rounds, pause
        self.stop = threading.Event()
        self.sent = 0

    def run(self) -> None:
        settings = BusSettings(mode="client", connect=[self.endpoint])

        def opened():
            try:
                return open_session(settings)
            except Exception:  # noqa: BLE001 - the router is not up yet
                return self.stop.is_set()  # stopped: give up

        session = waiting.poll(opened, 30, 0.05)
        if not isinstance(session, zenoh.Session):
            return
        try:
            for _ in range(self.rounds):
                if self.stop.is_set():
                    break
                for key in garbage_keys(self.robot_id):
                    for payload in GARBAGE:
                        session.put(key, payload)
                        self.sent += 1
                time.sleep(self.pause)  # the spray's pace (the garbage is under test)
        finally:
            session.close()


def test_garbage_on_every_key_is_counted_and_changes_nothing(cli_factory):
    # lock-stepped: the same run with and without garbage sprayed during it
    cli = cli_factory(robot())
    clean = sim(cli, "--steps", "200", "--seed", "2")
    sprayer = Sprayer(cli.endpoint, ROBOT["robot_id"], rounds=150)
    sprayer.start()
    try:  # on the endpoint the sprayer targets (a sim otherwise listens on a free port)
        dirty = sim(cli, "--steps", "200", "--seed", "2", "--endpoint", cli.endpoint)
    finally:
        sprayer.stop.set()
        sprayer.join(10)
    assert sprayer.sent > 1000
    assert dirty == clean

    # real time: every service survives and counts what it rejected
    cli.up("--tick", "0.1")
    cli.wait_for(lambda: set(SERVICES) <= set(cli.services()), 30, "every service alive")
    sprayer = Sprayer(cli.endpoint, ROBOT["robot_id"], rounds=20)
    sprayer.start()
    sprayer.join(30)
    listed = cli.wait_for(
        lambda: (s := cli.services()) and all((s.get(n) or {}).get("rejected", 0) > 0 for n in SERVICES) and s,
        10,
        "every service counting rejects",
    )
    assert set(SERVICES) | {"clock"} <= set(listed)
    assert all(listed[n]["restarts"] == 0 and listed[n]["errors"] == 0 for n in SERVICES)
