"""Runtime benchmark: stimulus-to-decision latency of the running robot, and a --sim run.

    python benchmarks/runtime.py [--trials 1000] [--sim-runs 3] [--steps 300] [--json results.json]

1. **Stimulus -> decision** of a real-time ``minibus up`` with a trained model, hunger 90
   and no simulated user: per trial a ``Stimulus(broccoli)`` onset and offset, timed from
   the ``put`` to the raw callback that receives the ``eat`` decision and the pause (three
   hops through the router), only in the quiet part of each step (:func:`latency_trials`).
2. **Raw zenoh** in the same run: ping-pong through the robot's router and a router of
   its own, and a raw chain of ``CHAIN_HOPS`` hops (the onset's p99 target: within 3x).
3. **``minibus up --sim --steps 300 --seed 0``**, ``--sim-runs`` times: the clock's
   ``clock_finished`` seconds (per phase) and the command's wall time.

``--baseline DIR`` (``--repeat N``) measures 1. with another tree too, interleaved. Every
subprocess runs in its own process group. Exit status 1 when the p99 or --sim target is missed.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import os
import queue
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bus as busbench  # noqa: E402  benchmarks/bus.py: raw ping-pong, free ports, machine info

from minibus.bus import BusSettings, open_session  # noqa: E402
from minibus.bus.keys import Keys  # noqa: E402
from minibus.bus.schemas import Decision, HomeostasisState, Stimulus, Tick  # noqa: E402
from minibus.errors import UserError  # noqa: E402
from minibus.log import configure  # noqa: E402
from minibus.service import Phase  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
ROBOT = REPO / "config" / "robot.yaml"
QUIET_AFTER = 0.03  # s after the last tick of a step before trials may start
GUARD_BEFORE = 0.15  # s before the next step is due when trials stop
STARTUP_TIMEOUT = 60.0  # s for the robot to come up
TARGET_P99_MS = 5.0
TARGET_CHAIN_RATIO = 3.0  # onset -> decision p99 within 3x a raw chain of equal hops
CHAIN_HOPS = 3  # the stimulus's path: bench -> dopamine -> arbiter -> bench, each hop through the router
EAT_EFFECT = 0.1  # hunger a step of eating takes away in the latency robot (default 10): it stays hungry
TARGET_SIM_S = 3.0


def percentile(values: list[int], q: float) -> float:
    """ns -> ms."""
    return busbench.percentile(values, q) / 1000.0


def summary_ms(values: list[int]) -> dict[str, Any]:
    if not values:
        return {"n": 0, "p50_ms": None, "p90_ms": None, "p99_ms": None, "mean_ms": None, "max_ms": None}
    return {
        "n": len(values),
        "p50_ms": percentile(values, 0.50),
        "p90_ms": percentile(values, 0.90),
        "p99_ms": percentile(values, 0.99),
        "mean_ms": statistics.fmean(values) / 1e6,
        "max_ms": max(values) / 1e6,
    }


# -- subprocesses -----------------------------------------------------------------------


class Procs:
    """Every subprocess of the run, each in its own session; all killed by ``close``."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: list[subprocess.Popen] = []
        self.env = {**os.environ, "MINIBUS_LOG_FORMAT": "json", "OPENBLAS_NUM_THREADS": "1"}

    def start(self, name: str, *args: str, tree: Path = REPO) -> subprocess.Popen:
        """``tree``: the source tree to run (another commit's, for a before/after in one run)."""
        out, err = self.tmp / f"{name}.out", self.tmp / f"{name}.err"
        env = self.env if tree == REPO else {**self.env, "PYTHONPATH": str(tree)}
        with open(out, "w") as fo, open(err, "w") as fe:
            proc = subprocess.Popen(
                [sys.executable, "-m", "minibus.cli.main", *args],
                cwd=tree,
                env=env,
                stdout=fo,
                stderr=fe,
                text=True,
                start_new_session=True,
            )
        proc.out_path, proc.err_path = out, err  # type: ignore[attr-defined]
        self.procs.append(proc)
        return proc

    def run(self, name: str, *args: str, timeout: float) -> tuple[subprocess.Popen, float]:
        """Run to completion (bounded); returns the process and its wall time."""
        t0 = time.perf_counter()
        proc = self.start(name, *args)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill(proc)
            raise TimeoutError(
                f"`minibus {' '.join(args)}` did not finish in {timeout:g} s (see {proc.err_path})"
            ) from None  # type: ignore[attr-defined]
        return proc, time.perf_counter() - t0

    @staticmethod
    def kill(proc: subprocess.Popen) -> None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the supervisor and every child it spawned
        except (ProcessLookupError, PermissionError):
            pass
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass

    def stop(self, proc: subprocess.Popen, grace: float = 15.0) -> None:
        """SIGINT (the supervisor stops its children), then the group's SIGKILL."""
        if proc.poll() is None:
            try:
                proc.send_signal(signal.SIGINT)
                proc.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                pass
        self.kill(proc)

    def close(self) -> None:
        for proc in self.procs:
            self.kill(proc)


def robot_config(port: int, *, latency: bool, robot: Path | None = None) -> dict:
    """``robot`` (default this tree's ``config/robot.yaml``; another tree's for a baseline
    run, whose config may lack keys this tree added) on ``port``."""
    raw = yaml.safe_load((robot or ROBOT).read_text())
    raw = copy.deepcopy(raw)
    raw["bus"] = {**raw.get("bus", {}), "mode": "embedded", "endpoint": f"tcp/127.0.0.1:{port}"}
    if latency:
        for s in raw["services"]:
            if s["name"] == "simuser":
                s["enabled"] = False
            if s["name"] == "homeostasis":
                s["params"] = {"initial": {"hunger": 90, "thirst": 5, "fatigue": 5, "boredom": 5}}
        # hunger must stay active for every trial: with the paper's candidate rule eat is
        # possible only while its own deficit is active, and the robot eats on the step
        # after a trial (that step's perception holds the broccoli seen since the step
        # before); with the default effect (10 a step) hunger would fall below the
        # activation threshold in a few seconds and no trial would lead to a decision. A
        # bite takes EAT_EFFECT of hunger away: ~90 steps of trials leave it above 80.
        for proc in raw["processes"]:
            if proc["deficit"] == "hunger":
                proc["effect"] = EAT_EFFECT
        # the trials come faster than a person would show things (the trust defaults: 5
        # stimuli and 2 previews acted on a second): the rate limits are lifted, so every
        # trial is a stimulus -> decision, not a refusal
        raw["trust"] = {
            **raw.get("trust", {}),
            "stimulus_rate": 1000.0,
            "stimulus_burst": 1000,
            "preview_rate": 1000.0,
            "preview_burst": 1000,
        }
    return raw


def write_config(tmp: Path, name: str, raw: dict) -> Path:
    path = tmp / name
    path.write_text(yaml.safe_dump(raw))
    return path


def sim_run_setup(tmp: Path, name: str, tree: Path = REPO) -> tuple[Path, dict[str, str]]:
    """The config (the default robot of ``tree`` on a free port, no latency robot) and
    the environment of a ``minibus up --sim`` of the source tree ``tree``."""
    cfg = write_config(
        tmp, f"{name}.yaml", robot_config(busbench.free_port(), latency=False, robot=tree / "config" / "robot.yaml")
    )
    env = {**os.environ, "MINIBUS_LOG_FORMAT": "json", "OPENBLAS_NUM_THREADS": "1"}
    if tree != REPO:
        env["PYTHONPATH"] = str(tree)
    return cfg, env


def json_events(text: str) -> list[dict]:
    out = []
    for line in text.splitlines():
        if line.startswith("{"):
            try:
                out.append(json.loads(line))
            except ValueError:
                pass
    return out


# -- latency ----------------------------------------------------------------------------


class Watcher:
    """Raw zenoh callbacks on decision, clock ticks and homeostasis (timestamps first)."""

    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self.decisions: queue.Queue[tuple[int, Decision]] = queue.Queue()
        self.lock = threading.Lock()
        self.ticks: list[tuple[int, int, int]] = []  # (arrival ns, step, phase)
        self.hunger: list[float] = []
        self.bad = 0
        self.subs = [
            session.declare_subscriber(keys.decision(), self._on_decision),
            session.declare_subscriber(keys.clock_tick(), self._on_tick),
            session.declare_subscriber(keys.homeostasis_state(), self._on_state),
        ]

    def _on_decision(self, sample: zenoh.Sample) -> None:
        t = time.perf_counter_ns()
        try:
            self.decisions.put((t, Decision.model_validate_json(sample.payload.to_bytes())))
        except ValueError:
            self.bad += 1

    def _on_tick(self, sample: zenoh.Sample) -> None:
        t = time.perf_counter_ns()
        try:
            tick = Tick.model_validate_json(sample.payload.to_bytes())
        except ValueError:
            self.bad += 1
            return
        with self.lock:
            self.ticks.append((t, tick.step, tick.phase))

    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            state = HomeostasisState.model_validate_json(sample.payload.to_bytes())
        except ValueError:
            self.bad += 1
            return
        with self.lock:
            self.hunger.append(state.deficits.get("hunger", float("nan")))

    def ticks_between(self, t0: int, t1: int) -> int:
        with self.lock:
            return sum(1 for t, _s, _p in reversed(self.ticks[-64:]) if t0 <= t <= t1)

    def step_times(self) -> tuple[int | None, int | None, int | None]:
        """(latest step, arrival of its first tick, arrival of its last tick) once the latest
        step has ticked its last phase (the highest seen), else (None, None, None): a step
        whose later phases are still to come is not quiet, however long its earlier ones
        took (under load a phase can outlast ``QUIET_AFTER``, and the trials would then
        overlap the step's next tick)."""
        with self.lock:
            if not self.ticks:
                return None, None, None
            last_phase = max(p for _t, _s, p in self.ticks[-64:])
            step = self.ticks[-1][1]
            mine = [(t, p) for t, s, p in self.ticks[-64:] if s == step]
            if not any(p == last_phase for _t, p in mine):
                return None, None, None
            return step, min(t for t, _p in mine), max(t for t, _p in mine)

    def drain(self) -> list[tuple[int, Decision]]:
        out = []
        while True:
            try:
                out.append(self.decisions.get_nowait())
            except queue.Empty:
                return out

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


def connect(endpoint: str, proc: subprocess.Popen, timeout: float) -> zenoh.Session:
    """A client session to the robot's embedded router, once it listens."""
    deadline = time.monotonic() + timeout
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"minibus up exited with {proc.returncode} (see {proc.err_path})")
        try:
            return open_session(BusSettings(mode="client", connect=[endpoint]))
        except UserError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def wait_alive(session: zenoh.Session, keys: Keys, names: set[str], proc: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    alive: set[str] = set()
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"minibus up exited with {proc.returncode} (see {proc.err_path})")
        alive = set()
        for reply in session.liveliness().get(keys.alive("*"), timeout=1.0):
            if reply.ok is not None:
                alive.add(str(reply.ok.key_expr).rsplit("/", 1)[-1])
        if names <= alive:
            return
        time.sleep(0.2)
    raise TimeoutError(f"services not alive after {timeout:g} s: {sorted(names - alive)}")


def wait_decision(w: Watcher, match, deadline_ns: int, others: list[Decision]) -> int | None:
    """Arrival time of the first decision ``match`` accepts before the deadline; the
    decisions that do not match are appended to ``others``."""
    while True:
        remaining = (deadline_ns - time.perf_counter_ns()) / 1e9
        if remaining <= 0:
            return None
        try:
            t, dec = w.decisions.get(timeout=remaining)
        except queue.Empty:
            return None
        if match(dec):
            return t
        others.append(dec)


def is_onset(d: Decision) -> bool:
    return d.action == "eat" and d.previous != "eat"


def is_offset(d: Decision) -> bool:
    return d.action is None and d.previous == "eat"


def latency_trials(
    session: zenoh.Session,
    keys: Keys,
    w: Watcher,
    trials: int,
    warmup: int,
    tick: float,
    timeout: float,
    gap: float,
    budget: float,
) -> dict[str, Any]:
    """Runs the latency trials and returns their latencies and counts.

    How trials are kept clean of the clock's steps (every ``--tick`` s the clock ticks the
    phases, which publishes a regular ``Decision`` too, and an action that is running at the
    ACT tick applies its effect to hunger): this process subscribes to ``clock/tick/*`` and
    runs trials only in the quiet part of each step, from ``QUIET_AFTER`` after the tick of
    the step's last phase until ``GUARD_BEFORE`` before the next step is due. Every trial ends with the
    offset, but the step after a trial still perceives the broccoli seen since the step
    before, so the robot eats a bite then (``EAT_EFFECT``): hunger stays far above the
    activation threshold (checked: the lowest hunger seen is reported).
    A trial during which any tick arrived is discarded (counted as ``overlapped``); a
    decision is matched on content (onset: action eat, previous not eat; offset: action
    None, previous eat) and any other decision received inside a trial is counted. Every
    wait is bounded (``--trial-timeout`` per decision; timeouts are counted, and the trial
    is dropped). Every subprocess runs in its own process group, killed at the end, also on
    an error or Ctrl-C; every session is closed.
    """
    pub = session.declare_publisher(keys.stimulus("broccoli"))
    on = Stimulus(name="broccoli", present=True, source="bench").model_dump_json().encode()
    off = Stimulus(name="broccoli", present=False, source="bench").model_dump_json().encode()
    onsets: list[int] = []
    offsets: list[int] = []
    counts = {
        "attempted": 0,
        "warmup": 0,
        "overlapped": 0,
        "timeouts_onset": 0,
        "timeouts_offset": 0,
        "other_decisions": 0,
        "explored": 0,
    }
    others: list[Decision] = []
    started = time.monotonic()
    guard_ns, quiet_ns, period_ns = int(GUARD_BEFORE * 1e9), int(QUIET_AFTER * 1e9), int(tick * 1e9)
    try:
        while len(onsets) < trials and time.monotonic() - started < budget:
            step, first, last = w.step_times()
            now = time.perf_counter_ns()
            if step is None or now < last + quiet_ns or now > first + period_ns - guard_ns:
                time.sleep(0.002)  # not in the quiet part of a step: wait for it
                continue
            w.drain()  # the step's own decision, and anything late
            counts["attempted"] += 1
            others.clear()
            # onset -> eat
            t0 = time.perf_counter_ns()
            pub.put(on)
            t1 = wait_decision(w, is_onset, t0 + int(timeout * 1e9), others)
            if t1 is None:
                counts["timeouts_onset"] += 1
            time.sleep(gap)
            # offset -> pause (also after a lost onset: broccoli must be gone at the next step)
            t2 = time.perf_counter_ns()
            pub.put(off)
            t3 = wait_decision(w, is_offset, t2 + int(timeout * 1e9), others) if t1 is not None else None
            if t1 is not None and t3 is None:
                counts["timeouts_offset"] += 1
            counts["other_decisions"] += len(others)
            end = t3 if t3 is not None else time.perf_counter_ns()
            if w.ticks_between(t0, end + 1):
                counts["overlapped"] += 1
            elif t1 is not None and t3 is not None:
                if counts["warmup"] < warmup:
                    counts["warmup"] += 1
                else:
                    onsets.append(t1 - t0)
                    offsets.append(t3 - t2)
            time.sleep(gap)
    finally:
        pub.put(off)
        pub.undeclare()
    with w.lock:
        hunger = list(w.hunger)
    counts.update(
        measured=len(onsets),
        seconds=round(time.monotonic() - started, 2),
        hunger_min=min(hunger) if hunger else None,
        hunger_max=max(hunger) if hunger else None,
        steps_seen=len(hunger),
    )
    return {"onset": summary_ms(onsets), "offset": summary_ms(offsets), "counts": counts}


def raw_pingpong(endpoint: str | None, rounds: int, warmup: int) -> dict[str, Any]:
    """Raw ping-pong through ``endpoint``'s router, or through a router of our own."""
    router = None
    if endpoint is None:
        endpoint = f"tcp/127.0.0.1:{busbench.free_port()}"
        router = open_session(BusSettings(mode="embedded", endpoint=endpoint), "router")
    settings = BusSettings(mode="client", connect=[endpoint])
    try:
        far = busbench.Far("raw", "pingpong", settings, 0)
        session = open_session(settings)
        try:
            rtts = busbench.near_raw_pingpong(session, rounds, warmup)
        finally:
            session.close()
            far.finish()
    finally:
        if router is not None:
            router.close()
    return summary_ms(rtts)


def raw_chain(endpoint: str, hops: int, rounds: int, warmup: int) -> dict[str, Any]:
    """Round trips through a raw chain of ``hops`` hops through ``endpoint``'s router:
    this process puts, ``hops - 1`` raw relays (a child process each, passing the bytes on
    to the next key) and back to this process: the raw counterpart of a stimulus that
    crosses ``hops - 1`` services before its decision comes back."""
    settings = BusSettings(mode="client", connect=[endpoint])
    keys = [busbench.PING, *(f"mini/bench/stimulus/relay{i}" for i in range(1, hops - 1)), busbench.PONG]
    relays = []
    try:
        for src, dst in zip(keys, keys[1:]):
            relays.append(busbench.Far("raw", f"relay:{src}>{dst}", settings, 0))
        session = open_session(settings)
        try:
            rtts = busbench.near_raw_pingpong(session, rounds, warmup)
        finally:
            session.close()
    finally:
        for far in relays:
            far.finish()
    return summary_ms(rtts)


@dataclass
class LatencyRobot:
    """A running latency robot (see :func:`latency_robot`)."""

    sup: subprocess.Popen  #: the `minibus up` process
    cfg: Path  #: its config file
    endpoint: str  #: where its router listens (or the router it joined)
    keys: Keys
    session: zenoh.Session  #: the benchmark's client session on it
    watcher: Watcher
    startup_s: float  #: from the start of `minibus up` to its first whole step


@contextlib.contextmanager
def latency_robot(
    procs: Procs,
    tmp: Path,
    model: Path,
    *,
    tick: float = 1.0,
    tag: str = "latency",
    raw: dict | None = None,
    endpoint: str | None = None,
    tree: Path = REPO,
):
    """Start the trained, hungry real-time robot of the latency trials, wait until every
    service is alive and a whole step was seen, yield a :class:`LatencyRobot`; on the way
    out (also on an error) close the watcher and the session and stop the robot.

    ``raw``: the robot's config (default :func:`robot_config` on a free port, embedded
    router); ``endpoint``: where to connect (default the config's own router); ``tree``: the
    source tree that runs the robot (a baseline's)."""
    raw = (
        raw
        if raw is not None
        else robot_config(busbench.free_port(), latency=True, robot=tree / "config" / "robot.yaml")
    )
    endpoint = endpoint or raw["bus"]["endpoint"]
    cfg = write_config(tmp, f"{tag}.yaml", raw)
    keys = Keys(raw["robot_id"])
    names = {s["name"] for s in raw["services"] if s.get("enabled", True)}
    sup = procs.start(
        f"{tag}-up",
        "up",
        "--config",
        str(cfg),
        "--model",
        str(model),
        "--tick",
        str(tick),
        "--state",
        str(tmp / f"{tag}-state"),
        tree=tree,
    )
    try:
        t_up = time.monotonic()
        session = connect(endpoint, sup, STARTUP_TIMEOUT)
        try:
            wait_alive(session, keys, names, sup, STARTUP_TIMEOUT)
            w = Watcher(session, keys)
            try:
                # a whole step seen (homeostasis has spoken, the dopamine engine knows it is real time)
                deadline = time.monotonic() + STARTUP_TIMEOUT
                while time.monotonic() < deadline and len(w.hunger) < 2:
                    time.sleep(0.05)
                if len(w.hunger) < 2:
                    raise TimeoutError("the robot's clock does not step")
                print(f"  robot up ({len(names)} services)", file=sys.stderr, flush=True)
                yield LatencyRobot(sup, cfg, endpoint, keys, session, w, time.monotonic() - t_up)
            finally:
                w.close()
        finally:
            session.close()
    finally:
        procs.stop(sup)


def measure_latency(
    procs: Procs, tmp: Path, model: Path, args, tree: Path = REPO, tag: str = "latency"
) -> dict[str, Any]:
    with latency_robot(procs, tmp, model, tick=args.tick, tree=tree, tag=tag) as robot:
        print(f"  {args.trials} trials ...", file=sys.stderr, flush=True)
        result = latency_trials(
            robot.session,
            robot.keys,
            robot.watcher,
            args.trials,
            args.warmup,
            args.tick,
            args.trial_timeout,
            args.gap,
            args.budget,
        )
        result["startup_s"] = robot.startup_s
        print("  raw ping-pong through the robot's router and through a raw router ...", file=sys.stderr, flush=True)
        result["raw_robot_router"] = raw_pingpong(robot.endpoint, args.rounds, 200)
        print(f"  a raw chain of {CHAIN_HOPS} hops through the robot's router ...", file=sys.stderr, flush=True)
        result["raw_chain"] = raw_chain(robot.endpoint, CHAIN_HOPS, args.rounds, 200)
        result["raw_own_router"] = raw_pingpong(None, args.rounds, 200)
    errors = [e for e in json_events(robot.sup.err_path.read_text()) if e.get("level") in ("error", "critical")]
    result["robot_errors"] = [f"{e.get('service', '?')}: {e.get('event')}" for e in errors][:10]
    return result


# -- sim --------------------------------------------------------------------------------


def measure_sim(procs: Procs, tmp: Path, args) -> list[dict[str, Any]]:
    runs = []
    for i in range(args.sim_runs):
        cfg = write_config(tmp, f"sim{i}.yaml", robot_config(busbench.free_port(), latency=False))
        proc, wall = procs.run(
            f"sim{i}",
            "up",
            "--config",
            str(cfg),
            "--sim",
            "--steps",
            str(args.steps),
            "--seed",
            "0",
            "--log-level",
            "info",
            timeout=180,
        )
        if proc.returncode != 0:
            raise RuntimeError(f"sim run {i} exited with {proc.returncode} (see {proc.err_path})")
        fin = [e for e in json_events(proc.err_path.read_text()) if e.get("event") == "clock_finished"]
        if not fin:
            raise RuntimeError(f"sim run {i}: no clock_finished line (see {proc.err_path})")
        events = json_events(proc.err_path.read_text())
        runs.append(
            {
                "steps": fin[-1]["steps"],
                "seconds": fin[-1]["seconds"],
                "phases": {int(p): x for p, x in fin[-1]["phases"].items()},
                "wall_s": wall,
                "tick_resent": sum(1 for e in events if e.get("event") == "tick_resent"),
            }
        )
        print(
            f"  sim run {i + 1}/{args.sim_runs}: steps {fin[-1]['seconds']:.2f} s, command {wall:.2f} s",
            file=sys.stderr,
            flush=True,
        )
    return runs


# -- report -----------------------------------------------------------------------------


def machine_info() -> dict[str, Any]:
    """The machine, the code and the load average at the start, for a benchmark's report."""
    info = busbench.machine()
    info["git"] = git_state()
    info["loadavg_start"] = " ".join(f"{x:.1f}" for x in os.getloadavg())
    return info


@contextlib.contextmanager
def workspace(prefix: str, keep: bool = False, train_rounds: int = 300):
    """A temporary directory, the processes started in it and a model trained there:
    yields ``(tmp, procs, model, train_seconds)``. On leaving, every process is stopped and
    the directory removed, unless ``keep`` or an error (whose logs it points to) keeps it."""
    tmp = Path(tempfile.mkdtemp(prefix=prefix))
    procs = Procs(tmp)
    try:
        print("training the model ...", file=sys.stderr, flush=True)
        model = tmp / "model.npz"
        proc, train_s = procs.run(
            "train", "train", "--rounds", str(train_rounds), "--out", str(model), "--seed", "1", timeout=120
        )
        if proc.returncode != 0:
            raise RuntimeError(f"minibus train exited with {proc.returncode} (see {proc.err_path})")
        yield tmp, procs, model, train_s
    except KeyboardInterrupt:
        raise
    except BaseException:
        keep = True  # the logs the error message points to
        raise
    finally:
        procs.close()
        if keep:
            print(f"logs and configs kept in {tmp}", file=sys.stderr)
        else:
            shutil.rmtree(tmp, ignore_errors=True)


def git_state() -> dict[str, Any]:
    """The commit measured, and the files that differ from it (the working tree is what runs)."""

    def git(*a: str) -> str:
        try:
            return subprocess.run(["git", *a], cwd=REPO, capture_output=True, text=True, timeout=10).stdout
        except (OSError, subprocess.TimeoutExpired):
            return ""

    dirty = [line[3:] for line in git("status", "--porcelain", "--untracked-files=no").splitlines()]
    return {"commit": git("rev-parse", "--short", "HEAD").strip(), "modified": dirty}


def fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def report(info: dict, args, train_s: float, lat: dict, sims: list[dict], total: float) -> dict:
    c = lat["counts"]
    print(
        f"\nmachine: {info['nproc']} cpus, {info['cpu']}, Python {info['python']}, zenoh {info['zenoh']}, "
        f"pydantic {info['pydantic']}; load average {info['loadavg_start']} at start, "
        f"{info['loadavg_end']} at end"
    )
    g = info["git"]
    print(
        f"code: commit {g['commit']}"
        + (f" + uncommitted changes in {', '.join(g['modified'])}" if g["modified"] else " (clean)")
    )
    print(
        f"model: minibus train --rounds {args.train_rounds} --seed 1 in {train_s:.2f} s; "
        f"robot up in {lat['startup_s']:.1f} s, tick {args.tick:g} s"
    )
    print(
        f"trials: {c['attempted']} attempted in {c['seconds']:.1f} s, {c['warmup']} warm-up, "
        f"{c['measured']} measured; discarded: {c['overlapped']} overlapped a tick, "
        f"{c['timeouts_onset']} onset / {c['timeouts_offset']} offset timeouts "
        f"({args.trial_timeout:g} s); {c['other_decisions']} other decisions inside trials; "
        f"hunger {fmt(c['hunger_min'], '.1f')}..{fmt(c['hunger_max'], '.1f')} over {c['steps_seen']} steps\n"
    )
    rows = [
        ("stimulus onset -> decision eat", lat["onset"], "3 hops"),
        ("stimulus offset -> decision pause", lat["offset"], "3 hops"),
        ("raw ping-pong, robot's router", lat["raw_robot_router"], "2 hops"),
        ("raw chain, robot's router", lat["raw_chain"], f"{CHAIN_HOPS} hops"),
        ("raw ping-pong, own raw router", lat["raw_own_router"], "2 hops"),
    ]
    head = f"{'latency':<36}{'n':>6}{'p50 ms':>9}{'p90 ms':>9}{'p99 ms':>9}{'max ms':>9}  path"
    print(head)
    print("-" * len(head))
    for name, r, path in rows:
        print(
            f"{name:<36}{r['n']:>6}{fmt(r['p50_ms'], '.3f'):>9}{fmt(r['p90_ms'], '.3f'):>9}"
            f"{fmt(r['p99_ms'], '.3f'):>9}"
            f"{fmt(r['max_ms'], '.3f'):>9}  {path}"
        )
    raw = lat["raw_robot_router"]
    ratios = {}
    for q in ("p50", "p99"):
        a, b = lat["onset"][f"{q}_ms"], raw[f"{q}_ms"]
        ratios[f"onset_{q}_over_raw"] = a / b if a and b else None
    chain = lat["raw_chain"]
    for q in ("p50", "p99"):
        a, b = lat["onset"][f"{q}_ms"], chain[f"{q}_ms"]
        ratios[f"onset_{q}_over_chain"] = a / b if a and b else None
    print(
        f"\nruntime / raw ping-pong (robot's router): p50 x{fmt(ratios['onset_p50_over_raw'])}, "
        f"p99 x{fmt(ratios['onset_p99_over_raw'])}"
    )
    print(
        f"runtime / raw chain of {CHAIN_HOPS} hops (robot's router): p50 x{fmt(ratios['onset_p50_over_chain'])}, "
        f"p99 x{fmt(ratios['onset_p99_over_chain'])}"
    )

    phase_names = {int(p): p.name for p in Phase}
    print(f"\n{'sim run':<10}{'steps s':>9}{'command s':>11}  per phase s (clock_finished)")
    for i, r in enumerate(sims):
        phases = ", ".join(f"{phase_names.get(p, p)} {x:.2f}" for p, x in sorted(r["phases"].items()))
        print(f"{i + 1:<10}{r['seconds']:>9.2f}{r['wall_s']:>11.2f}  {phases}")
    med_steps = statistics.median(r["seconds"] for r in sims) if sims else None
    med_wall = statistics.median(r["wall_s"] for r in sims) if sims else None
    print(f"{'median':<10}{fmt(med_steps):>9}{fmt(med_wall):>11}")

    p99 = lat["onset"]["p99_ms"]
    lat_ok = p99 is not None and p99 < TARGET_P99_MS and c["measured"] >= args.trials
    sim_ok = med_steps is not None and med_steps < TARGET_SIM_S
    chain_ratio = ratios["onset_p99_over_chain"]
    chain_ok = chain_ratio is not None and chain_ratio <= TARGET_CHAIN_RATIO and c["measured"] >= args.trials
    print(
        f"\ntarget p99 onset -> decision <= {TARGET_CHAIN_RATIO:g}x a raw chain of {CHAIN_HOPS} hops: "
        f"x{fmt(chain_ratio)} ({'ok' if chain_ok else 'MISSED'}"
        f"{'' if c['measured'] >= args.trials else ', too few trials'})"
    )
    print(
        f"\ntarget p99 onset -> decision < {TARGET_P99_MS:g} ms: {fmt(p99, '.3f')} ms "
        f"({'ok' if lat_ok else 'MISSED'}{'' if c['measured'] >= args.trials else ', too few trials'})"
    )
    print(
        f"target {args.steps} simulated steps < {TARGET_SIM_S:g} s: median {fmt(med_steps)} s of steps "
        f"({'ok' if sim_ok else 'MISSED'}); whole command median {fmt(med_wall)} s"
    )
    print(f"\ntotal {total:.1f} s")
    return {
        "machine": info,
        "args": vars(args),
        "train_s": train_s,
        "latency": lat,
        "ratios": ratios,
        "sim": {"runs": sims, "median_steps_s": med_steps, "median_command_s": med_wall},
        "targets": {
            "p99_ms": {"target": TARGET_P99_MS, "value": p99, "ok": lat_ok},
            "p99_over_chain": {"target": TARGET_CHAIN_RATIO, "value": chain_ratio, "ok": chain_ok},
            "sim_s": {"target": TARGET_SIM_S, "value": med_steps, "ok": sim_ok},
        },
        "total_s": total,
    }


def report_pairs(pairs: list[dict], baseline: Path) -> None:
    """Before (``baseline``) and after, each pair measured back to back."""

    def row(name: str, r: dict) -> str:
        on, ch = r["onset"], r["raw_chain"]
        ratio = on["p99_ms"] / ch["p99_ms"] if on["p99_ms"] and ch["p99_ms"] else None
        return (
            f"{name:<22}{on['n']:>6}{fmt(on['p50_ms'], '.3f'):>10}{fmt(on['p99_ms'], '.3f'):>10}"
            f"{fmt(ch['p50_ms'], '.3f'):>10}{fmt(ch['p99_ms'], '.3f'):>10}{'x' + fmt(ratio):>10}"
        )

    print(f"\nbefore ({baseline}) and after, back to back:")
    print(f"{'run':<22}{'n':>6}{'onset p50':>10}{'onset p99':>10}{'chain p50':>10}{'chain p99':>10}{'p99/chain':>10}")
    for i, pair in enumerate(pairs):
        print(row(f"after {i + 1}", pair["after"]))
        print(row(f"before {i + 1}", pair["before"]))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=1000, help="measured onset trials (default 1000)")
    p.add_argument("--warmup", type=int, default=20, help="trials run first and not measured (default 20)")
    p.add_argument("--trial-timeout", type=float, default=1.0, help="s to wait for each decision (default 1)")
    p.add_argument(
        "--gap", type=float, default=0.005, help="s between an event's decision and the next event (default 0.005)"
    )
    p.add_argument("--budget", type=float, default=90.0, help="s at most for the trials (default 90)")
    p.add_argument("--tick", type=float, default=1.0, help="wall s per step of the real-time robot (default 1)")
    p.add_argument("--rounds", type=int, default=2000, help="raw ping-pong round trips (default 2000)")
    p.add_argument("--train-rounds", type=int, default=300, help="rounds of `minibus train` (default 300)")
    p.add_argument("--sim-runs", type=int, default=3, help="runs of the --sim benchmark (default 3)")
    p.add_argument("--steps", type=int, default=300, help="steps of each --sim run (default 300)")
    p.add_argument("--json", metavar="PATH", default=None, help="also write the results as JSON")
    p.add_argument("--keep", action="store_true", help="keep the temporary directory (configs, logs)")
    p.add_argument(
        "--baseline",
        metavar="DIR",
        type=Path,
        default=None,
        help="also measure the latency robot of this source tree (e.g. `git archive 0f95fec | "
        "tar -x -C DIR`), interleaved with this tree's: before and after in one run",
    )
    p.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="with --baseline: latency runs of each tree, interleaved A B A B ... (default 1)",
    )
    args = p.parse_args(argv)
    if args.trials < 1 or args.rounds < 1 or args.sim_runs < 1 or args.steps < 1 or args.warmup < 0:
        p.error("--trials, --rounds, --sim-runs and --steps must be positive, --warmup non-negative")
    if args.tick < 4 * (QUIET_AFTER + GUARD_BEFORE):
        p.error(f"--tick must be at least {4 * (QUIET_AFTER + GUARD_BEFORE):g} s")
    configure("error")
    started = time.monotonic()
    info = machine_info()
    try:
        with workspace("minibus-bench-", args.keep, args.train_rounds) as (tmp, procs, model, train_s):
            print("latency: starting the robot ...", file=sys.stderr, flush=True)
            lat = measure_latency(procs, tmp, model, args)
            pairs = []
            if args.baseline is not None:
                for i in range(args.repeat):
                    after = lat if i == 0 else measure_latency(procs, tmp, model, args, tag=f"latency-a{i}")
                    print(f"latency: the baseline {args.baseline} ...", file=sys.stderr, flush=True)
                    before = measure_latency(procs, tmp, model, args, tree=args.baseline.resolve(), tag=f"latency-b{i}")
                    pairs.append({"after": after, "before": before})
            print(f"sim: {args.sim_runs} x minibus up --sim --steps {args.steps} ...", file=sys.stderr, flush=True)
            sims = measure_sim(procs, tmp, args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    info["loadavg_end"] = " ".join(f"{x:.1f}" for x in os.getloadavg())
    results = report(info, args, train_s, lat, sims, time.monotonic() - started)
    if pairs:
        results["baseline"] = {"dir": str(args.baseline), "pairs": pairs}
        report_pairs(pairs, args.baseline)
    if lat["robot_errors"]:
        print("robot errors: " + "; ".join(lat["robot_errors"]))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2, default=str)
    return 0 if results["targets"]["p99_ms"]["ok"] and results["targets"]["sim_s"]["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
