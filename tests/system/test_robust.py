"""Issue 10's attacks on a running robot, in subprocesses: learning that cannot be lost,
a watchdog, a robot split in parts."""

from __future__ import annotations

import os
import signal
import time

import numpy as np

from minibus.config.runtime import REPO_ROOT, read_yaml
from minibus.model import persistence
from minibus.model.config import ModelConfig
from minibus.model.dopamine import DopamineEngine
from tests.system.test_robot import robot
from tests.system.test_supervisor import DEMO

CONFIG = ModelConfig.from_mapping(read_yaml(REPO_ROOT / "config" / "robot.yaml"))


def test_a_second_robot_on_the_same_state_directory_is_a_clear_error(cli_factory, tmp_path):
    state = tmp_path / "state"
    first = cli_factory(DEMO)
    sup = first.up("--tick", "0.1", "--state", str(state))
    first.wait_for(lambda: "talker" in first.services(), 20, "first robot up")
    second = cli_factory(DEMO)  # another endpoint, the same state
    res = second.run("up", "--tick", "0.1", "--state", str(state), timeout=30)
    assert res.returncode == 2
    assert f"state directory {state} is in use by another robot (pid {sup.pid}" in res.stderr
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1
    sup.send_signal(signal.SIGINT)
    first.finish(sup, timeout=20)
    assert sup.returncode == 0


def test_a_corrupt_newest_checkpoint_falls_back_to_the_previous_and_stale_temps_go(cli_factory, tmp_path):
    state = tmp_path / "state"
    state.mkdir()
    ckpt = state / "dopamine.npz"
    good = DopamineEngine(CONFIG)
    good.w[:] = 0.25
    persistence.save(ckpt, good, keep=3)
    persistence.save(ckpt, good, keep=3)  # now dopamine.npz and dopamine.1.npz
    ckpt.write_bytes(b"torn by a full disk")
    stale = state / ".dopamine.npz.k1ll3d.tmp"
    stale.write_bytes(b"half a save")
    cli = cli_factory(robot())
    res = cli.run("up", "--sim", "--steps", "5", "--state", str(state), timeout=120)
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"{ckpt} is unusable" in res.stderr and f"resuming from {state / 'dopamine.1.npz'}" in res.stderr
    assert not stale.exists()
    assert np.isfinite(persistence.load(ckpt, CONFIG).w).all()  # the run saved a good newest one again


def test_a_failed_last_checkpoint_makes_the_run_fail_and_say_so(cli_factory, tmp_path):
    state = tmp_path / "state"
    cli = cli_factory(robot())
    sup = cli.up("--tick", "0.1", "--state", str(state))
    cli.wait_for(lambda: cli.services().get("dopamine", {}).get("msgs_out", 0) > 3, 60, "dopamine stepping")
    # the disk goes away under the robot (root can write a read-only directory, not this)
    os.rename(state, tmp_path / "moved")
    state.write_text("not a directory")
    sup.send_signal(signal.SIGINT)
    _, err = cli.finish(sup, timeout=30)
    assert sup.returncode == 1, err[-2000:]
    assert "what the robot learned could not be saved" in err
    assert "what the robot learned is in" not in err


# -- the watchdog -------------------------------------------------------------------------


def test_a_stopped_arbiter_is_killed_and_restarted_by_the_watchdog(cli_factory, tmp_path):
    """kill -STOP of the arbiter used to mean 0 decisions for as long as it stayed stopped."""
    raw = robot()
    raw["supervisor"]["watchdog"] = 2.0
    cli = cli_factory(raw)
    sup = cli.up("--tick", "0.1", "--state", str(tmp_path / "state"))
    pid = cli.wait_for(lambda: cli.services().get("arbiter", {}).get("pid"), 60, "arbiter up")
    cli.wait_for(lambda: cli.services().get("arbiter", {}).get("msgs_out", 0) > 3, 30, "arbiter deciding")
    os.kill(pid, signal.SIGSTOP)
    new = cli.wait_for(
        lambda: (a := cli.services().get("arbiter")) and a.get("pid") not in (None, pid) and a,
        30,
        "arbiter restarted with a new pid",
    )
    assert new["restarts"] == 1 and new["state"] in ("starting", "running")
    res = cli.run("echo", "decision", "--json", "--count", "3", "--timeout", "20")
    assert res.returncode == 0, res.stderr  # decisions again
    sup.send_signal(signal.SIGINT)
    _, err = cli.finish(sup, timeout=30)
    assert sup.returncode == 0, err[-2000:]
    assert f"arbiter (pid {pid}) is silent for" in err


def test_a_crash_looping_device_group_is_isolated_and_the_robot_runs_on_degraded(cli_factory):
    config = {
        **DEMO,
        "supervisor": {**DEMO["supervisor"], "max_restarts": 1},  # given up at the 2nd exit
        "services": [
            *DEMO["services"],
            {"name": "flaky", "class": "minibus.testing.demo:Crasher", "group": "devices", "params": {"after": 0.05}},
        ],
    }
    cli = cli_factory(config)
    sup = cli.up("--tick", "0.1")
    rows = cli.wait_for(
        lambda: (s := cli.services()) and s.get("flaky", {}).get("state") == "failed" and s,
        60,
        "the device group given up",
    )
    assert rows["flaky"]["robot_state"] == "degraded" and rows["flaky"]["pid"] is None
    assert rows["talker"]["state"] == "running"
    heard = rows["listener"].get("msgs_in", 0)
    cli.wait_for(lambda: cli.services().get("listener", {}).get("msgs_in", 0) > heard + 5, 20, "robot running on")
    table = cli.run("list", "--timeout", "0.5").stdout
    assert "degraded; given up: devices (keeps crashing" in table
    assert sup.poll() is None
    sup.send_signal(signal.SIGINT)
    _, err = cli.finish(sup, timeout=30)
    assert sup.returncode == 0
    assert "devices keeps crashing" in err and "(degraded)" in err


# -- echo and SIGINT ----------------------------------------------------------------------


def test_echo_stops_on_sigint_while_its_topic_floods(cli_factory):
    """`minibus echo` once did not exit within 10 s of SIGINT: the mailbox's drain ran until
    the inbox was empty, and under a flood it never was, so the loop never ran the
    signal's cancellation (reproduced 6/6 with this flood before the fix)."""
    import threading

    from minibus.bus.keys import Keys
    from minibus.bus.schemas import HomeostasisState
    from minibus.testing import Router

    d = {"fatigue": 10.0, "hunger": 60.0, "thirst": 10.0, "boredom": 10.0}
    payload = HomeostasisState(step=1, t=1.0, deficits=d, before=d, wellbeing=80.0).model_dump_json()
    cli = cli_factory(DEMO)
    with Router(robot_id="mini") as router:
        session = router.session()
        stop = threading.Event()

        def flood() -> None:
            pub = session.declare_publisher(Keys("mini").homeostasis_state())
            deadline = time.monotonic() + 90  # bounded whatever happens
            while not stop.is_set() and time.monotonic() < deadline:
                for _ in range(200):
                    pub.put(payload)
                time.sleep(0.001)  # the flood's pace (the flood is under test)

        thread = threading.Thread(target=flood, daemon=True)
        thread.start()
        try:
            echo = cli.start(
                "echo", "homeostasis", "--json", "--robot", "mini", "--connect", router.endpoint, "--timeout", "120"
            )
            cli.wait_for(lambda: echo.out_path.stat().st_size > 0, 60, "echo printing the flood")
            echo.send_signal(signal.SIGINT)
            start = time.monotonic()
            try:
                echo.wait(timeout=10)
            except Exception:  # noqa: BLE001 - the failure this test is about; the fixture kills it
                pass
            assert echo.returncode == 0, f"echo still running {time.monotonic() - start:.0f} s after SIGINT"
        finally:
            stop.set()
            thread.join(10)


def test_echo_refuses_a_payload_over_the_robots_cap_as_every_service_does(cli_factory):
    """`minibus echo` copied and decoded payloads of any size (a flood of 1 MB messages
    took it to 1.6 GB): it now applies the robot's ``trust.max_payload`` as the services do.
    A valid decision padded past the cap is refused; the next one is shown."""
    import json as _json
    import time

    from minibus.bus.keys import Keys
    from minibus.bus.schemas import Decision
    from minibus.testing import Router

    cli = cli_factory(DEMO)
    with Router(robot_id="mini") as router:
        session = router.session()
        key = Keys("mini").decision()
        big = Decision(step=1, t=1.0, action=None).model_dump_json().replace("{", "{" + " " * 70_000, 1)
        small = Decision(step=2, t=2.0, action=None).model_dump_json()
        echo = cli.start(
            "echo",
            "decision",
            "--json",
            "--count",
            "1",
            "--robot",
            "mini",
            "--connect",
            router.endpoint,
            "--timeout",
            "30",
        )
        deadline = time.monotonic() + 30
        while echo.poll() is None and time.monotonic() < deadline:
            session.put(key, big)
            session.put(key, small)
            time.sleep(0.1)  # the pace of the puts until echo has its one
        echo.wait(timeout=10)
        assert echo.returncode == 0, echo.err_path.read_text() if hasattr(echo, "err_path") else ""
        lines = echo.out_path.read_text().splitlines()
        assert len(lines) == 1 and _json.loads(lines[0])["step"] == 2, lines  # JSON only: the log is on stderr
        assert "over the 65536-byte cap" in echo.err_path.read_text()


# -- bounded memory -----------------------------------------------------------------------


def rss_kb(pid: int) -> int:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def retained_kb(pid: int) -> int:
    """The least of three RSS readings 0.5 s apart (one second ending now): what the process
    keeps, not a transient peak of its allocator between two collections."""
    readings = []
    for i in range(3):
        if i:
            time.sleep(0.5)  # the readings' spacing
        readings.append(rss_kb(pid))
    return min(readings)


def test_forged_future_steps_do_not_grow_the_supervisor(cli_factory, tmp_path):
    """Forged messages with fresh step numbers grew the supervisor (which hosts the router,
    the clock and the run's summary) by 164 MB in 60 s. Stated bound: under a flood of
    forged acknowledgements, dopamine telemetry and states with fresh far-future steps,
    while the robot runs fast real-time steps, the supervisor grows less than 12 MB
    between the 5th and the 17th second of the flood."""
    import threading

    import zenoh

    from minibus.bus.keys import Keys

    cli = cli_factory(DEMO)
    sup = cli.up("--tick", "0.01", "--state", str(tmp_path / "state"))
    cli.wait_for(lambda: cli.services().get("listener", {}).get("msgs_in", 0) > 10, 60, "robot stepping")
    keys = Keys(DEMO["robot_id"])
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["{cli.endpoint}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    stop = threading.Event()
    sent = [0]

    def flood() -> None:
        pubs = [
            session.declare_publisher(k)
            for k in (keys.clock_ack("talker"), keys.dopamine("eat"), keys.homeostasis_state())
        ]
        step = 10**9
        deadline = time.monotonic() + 60  # bounded whatever happens
        while not stop.is_set() and time.monotonic() < deadline:
            step += 1
            pubs[0].put(f'{{"service":"talker","step":{step},"phase":0}}')
            pubs[1].put(f'{{"action":"eat","step":{step},"t":1.0,"dopamine":1.0,"expected_reward":1.0}}')
            pubs[2].put(f'{{"step":{step},"t":1.0,"wellbeing":50.0,"deficits":{{"hunger":10.0}}}}')
            sent[0] += 3
            if step % 50 == 0:
                time.sleep(0.001)  # the flood's pace (the flood is under test)

    thread = threading.Thread(target=flood, daemon=True)
    thread.start()
    try:
        time.sleep(4)  # the stated bound is on the growth from the 5th to the 17th second of the flood:
        before = retained_kb(sup.pid)  # the window is what is under test
        time.sleep(11)
        after = retained_kb(sup.pid)
    finally:
        stop.set()
        thread.join(10)
        session.close()
    assert sent[0] > 50_000
    assert after - before < 12_000, f"supervisor grew {(after - before) / 1024:.1f} MB for {sent[0]} forged messages"
    # the clock's row with its health (under the flood a 0.5 s health query can go unanswered)
    clock = cli.wait_for(
        lambda: (c := cli.services().get("clock")) and "rejected" in c and c, 20, "the clock listed with its counters"
    )
    assert clock["rejected"] > 10_000  # the forgeries were refused and counted
    sup.send_signal(signal.SIGINT)
    cli.finish(sup, timeout=30)


# -- split across machines ----------------------------------------------------------------


def _listed(cli, ep: str, *extra: str) -> dict[str, dict]:
    """``minibus list --json`` through the router at ``ep``, by service ({} when it fails)."""
    import json

    res = cli.run("list", "--json", "--timeout", "0.5", "--connect", ep, *extra)
    return {r["service"]: r for r in map(json.loads, res.stdout.splitlines())} if res.returncode == 0 else {}


def _stop_parts(cli, *procs) -> None:
    """Ctrl-C every part of a split robot; each must stop cleanly."""
    for proc in procs:
        proc.send_signal(signal.SIGINT)
    for proc in procs:
        _, err = cli.finish(proc, timeout=30)
        assert proc.returncode == 0, err[-2000:]


def test_a_robot_split_in_two_parts_runs_through_an_external_router(cli_factory, tmp_path):
    """Two supervisors on one host, joined through an external router on loopback: the
    devices in one part, the rest (clock, dopamine, arbiter, ...) in the other."""
    from minibus.testing import Router

    raw = robot()
    cli = cli_factory(raw)
    with Router(robot_id=raw["robot_id"]) as router:
        ep = router.endpoint

        def listed() -> dict[str, dict]:
            return _listed(cli, ep)

        devices = cli.start("up", "--connect", ep, "--only", "devices", "--state", str(tmp_path / "a"))
        rest = cli.start("up", "--connect", ep, "--except", "devices", "--tick", "0.1", "--state", str(tmp_path / "b"))
        every = {s["name"] for s in raw["services"] if s.get("enabled", True)} | {"clock"}
        rows = cli.wait_for(lambda: (r := listed()) and every <= set(r) and r, 90, "both parts listed")
        assert rows["photosensor"]["pid"] != rows["dopamine"]["pid"]
        # the sensors are stepped by the clock of the other part, and their readings decide
        cli.wait_for(lambda: listed().get("photosensor", {}).get("msgs_out", 0) > 5, 30, "devices stepped")
        res = cli.run("echo", "decision", "--json", "--count", "3", "--timeout", "20", "--connect", ep)
        assert res.returncode == 0, res.stderr
        _stop_parts(cli, devices, rest)
        assert "(part: devices; the clock runs elsewhere)" in devices.err_path.read_text()


def test_a_secured_robot_split_in_two_parts(cli_factory, tmp_path):
    """The split robot with security on: the part with the clock embeds the secured router
    (mutual TLS, the derived ACL), the devices join it with their own certificates, and
    the operator's tools see both parts; a part without certificates is refused."""
    raw = robot()
    cli = cli_factory(raw)
    directory = str(tmp_path / "security")
    res = cli.run("security", "init", directory)
    assert res.returncode == 0, res.stderr
    ep = f"tls/127.0.0.1:{cli.port}"

    def listed() -> dict[str, dict]:
        return _listed(cli, ep, "--security", directory)

    rest = cli.start(
        "up",
        "--endpoint",
        ep,
        "--except",
        "devices",
        "--tick",
        "0.1",
        "--security",
        directory,
        "--state",
        str(tmp_path / "b"),
    )
    cli.wait_for(lambda: "dopamine" in listed(), 90, "the secured part with the router")
    stranger = cli.run("up", "--connect", ep, "--only", "devices", "--state", str(tmp_path / "c"), timeout=60)
    assert stranger.returncode == 2 and "Traceback" not in stranger.stderr, stranger.stderr[-2000:]
    devices = cli.start(
        "up", "--connect", ep, "--only", "devices", "--security", directory, "--state", str(tmp_path / "a")
    )
    every = {s["name"] for s in raw["services"] if s.get("enabled", True)} | {"clock"}
    cli.wait_for(lambda: every <= set(listed()), 90, "both parts listed")
    cli.wait_for(lambda: listed().get("photosensor", {}).get("msgs_out", 0) > 5, 30, "devices stepped")
    res = cli.run(
        "echo", "decision", "--json", "--count", "3", "--timeout", "20", "--connect", ep, "--security", directory
    )
    assert res.returncode == 0, res.stderr
    _stop_parts(cli, devices, rest)
