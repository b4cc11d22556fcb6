"""The supervisor behind ``minibus up``: the embedded router, the clock and the children.

Every enabled group runs in a child process (``spawn``, so no Zenoh session crosses a
``fork``), restarted one-for-one after ``backoff_initial * 2**k`` s (capped at
``backoff_max``). More than ``max_restarts`` deaths within ``window`` s stop the robot
(exit 1), unless the group is in ``isolate`` (default ``devices``): that group is given up
and the robot runs on *degraded*. A child exiting with status 2 (a user error) stops the
supervisor with exit 2; any other unrequested exit is a crash. A child none of whose
services sent a heartbeat for ``watchdog`` s is hung: killed and restarted. SIGINT/SIGTERM
sends every child SIGTERM, then SIGKILL after ``stop_grace`` s; exit 0, or 1 if a child
could not keep its work. The embedded router (bus mode ``embedded``) runs here, and the
clock on the router's own session (with ``bus.security``, on the supervisor's client
session, the identity the ACL names); the supervisor's own bus (health, the run summary)
is a client session, off the routing thread. Group and robot states are answered on
``supervisor/<id>``; a robot split across machines has one supervisor per part.
"""

from __future__ import annotations

import asyncio
import multiprocessing as mp
import os
import signal
import socket
import sys
import time
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

from minibus.bus import Bus, open_session, waiting
from minibus.bus.schemas import GroupState, Health, SupervisorStatus, Vocabulary
from minibus.bus.secdir import SUPERVISOR
from minibus.bus.trust import check
from minibus.config.imports import load_class
from minibus.config.runtime import RuntimeConfig, ServiceSpec
from minibus.config.spec import RobotSpec
from minibus.log import get_logger
from minibus.run.clock import Clock
from minibus.run.runner import EXIT_CONFIG, EXIT_LOST, child_main
from minibus.service import Phase, Service, ServiceContext

_SPAWN = mp.get_context("spawn")


@dataclass
class Child:
    """One child process: a group of one or more services."""

    name: str
    specs: list[ServiceSpec]
    process: Any = None
    restarts: int = 0
    failures: deque = field(default_factory=deque)
    restart_at: float | None = None
    stopping: bool = False
    state: str = "starting"  #: starting, running, restarting, failed
    started_at: float = 0.0
    heard_at: float | None = None  #: the last heartbeat of one of its services since its start
    reason: str = ""


class Supervisor:
    """Starts, watches and stops the services of one robot config."""

    def __init__(
        self,
        spec: RobotSpec,
        *,
        sim: bool = False,
        steps: int | None = None,
        period: float | None = None,
        log_level: str | None = None,
        seed: int = 0,
        run: dict[str, Any] | None = None,
        on_started: Callable[[Supervisor], Awaitable[None]] | None = None,
        before_clock: Callable[[Supervisor], Awaitable[None]] | None = None,
        on_finished: Callable[[Supervisor], Awaitable[None]] | None = None,
        groups: set[str] | None = None,
        clock: bool = True,
    ) -> None:
        """``groups``: run only these groups (``None``: all); ``clock``: run the clock here.
        A robot split in parts runs one supervisor per part, one of them with the clock.
        ``before_clock`` runs once the children are started, before the clock (a recorder
        that must hear the first tick)."""
        self.spec = spec  #: the validated robot: what every child is built from
        self.config: RuntimeConfig = spec.runtime
        self.vocabulary: Vocabulary = spec.vocabulary
        config = self.config
        self.sim, self.steps, self.period, self.log_level = sim, steps, period, log_level
        self.on_started, self.on_finished = on_started, on_finished
        self.before_clock = before_clock  # e.g. a recorder that must hear the first tick
        self.seed = seed
        self.run_options = {"sim": sim, **(run or {})}
        all_groups: dict[str, list[ServiceSpec]] = {}
        self.phases: dict[str, int] = {}
        self.stepped: dict[str, bool] = {}
        for spec in config.services:
            if spec.enabled:
                all_groups.setdefault(spec.group or spec.name, []).append(spec)
                # a wrong class path fails here, before anything starts
                cls = load_class(spec.cls, Service, "service class")
                phase = self.phases[spec.name] = spec.phase if spec.phase is not None else cls.phase
                self.stepped[spec.name] = (
                    spec.stepped if spec.stepped is not None else (phase is not None and phase != Phase.EXPRESS)
                )
        self.all_children = [Child(name, specs) for name, specs in all_groups.items()]
        self.children = [c for c in self.all_children if groups is None or c.name in groups]
        self.run_clock = clock
        self.log = get_logger(service="supervisor", robot_id=config.robot_id)
        self.error: str | None = None
        self.exit_code = 0
        self.router = None  # the embedded router's session
        self.session = None  # the supervisor's own client session (health, `minibus list`, summary)
        self.clock_session = None  # the clock's: the router's (embedded, no bus.security), else session
        self.bus: Bus | None = None
        self.clock: Clock | None = None
        self._stop = asyncio.Event()
        self.name = f"supervisor_{os.getpid()}"
        self.host = socket.gethostname()

    # -- children ------------------------------------------------------------------------
    def _spec(self, child: Child, spec: ServiceSpec) -> dict[str, Any]:
        v = self.vocabulary
        return {
            "name": spec.name,
            "cls": spec.cls,
            "params": spec.params,
            "robot_id": self.config.robot_id,
            "bus": self.config.bus.model_dump(),
            "vocabulary": {
                "stimuli": sorted(v.stimuli),
                "actions": sorted(v.actions),
                "processes": sorted(v.processes),
            },
            "spec": self.spec,
            "restarts": child.restarts,
            "phase": self.phases[spec.name],
            "stepped": self.stepped[spec.name],
            "seed": self.seed,
            "run": self.run_options,
            "health_period": self.config.supervisor.health_period,
            "log_level": self.log_level,
        }

    def _start(self, child: Child) -> None:
        specs = [self._spec(child, spec) for spec in child.specs]
        child.process = _SPAWN.Process(target=child_main, args=(specs,), name=f"minibus-{child.name}", daemon=False)
        child.process.start()
        child.restart_at = None
        child.state, child.started_at, child.heard_at = "starting", time.monotonic(), None
        self.log.info("child_started", child=child.name, pid=child.process.pid, restarts=child.restarts)

    def _check(self, child: Child, now: float) -> None:
        policy = self.config.supervisor
        proc = child.process
        if child.restart_at is not None:
            if now >= child.restart_at:
                self._start(child)
            return
        if child.state == "failed" or proc is None:
            return
        if proc.exitcode is None:
            self._watch(child, now)
            return
        code = proc.exitcode
        proc.join()
        self.log.warning("child_exited", child=child.name, exitcode=code)
        if code == EXIT_CONFIG:
            self._fail(f"service {child.name!r} cannot run (see the error above)", EXIT_CONFIG)
            return
        child.failures.append(now)
        while child.failures and now - child.failures[0] > policy.window:
            child.failures.popleft()
        if len(child.failures) > policy.max_restarts:
            why = f"{len(child.failures)} exits in {policy.window:g} s"
            if child.name in policy.isolate:
                self._isolate(child, why)
            else:
                self._fail(f"service {child.name!r} keeps crashing ({why}); giving up", 1)
            return
        delay = min(policy.backoff_initial * 2 ** (len(child.failures) - 1), policy.backoff_max)
        child.restarts += 1
        child.restart_at = now + delay
        child.state = "restarting"
        self.log.warning("child_restart_scheduled", child=child.name, delay=delay, restarts=child.restarts)

    def _watch(self, child: Child, now: float) -> None:
        """Kill a running child whose services have all been silent for ``watchdog`` s."""
        timeout = self.config.supervisor.watchdog
        if timeout <= 0:
            return
        # a start (spawn, imports, loading a model) may take longer than a beat on a busy machine
        grace = max(timeout, self.config.clock.startup_timeout)
        since = child.heard_at if child.heard_at is not None else child.started_at + grace
        if now - since > timeout:
            child.reason = f"silent for {now - since:.1f} s (no health heartbeat)"
            self.log.error("child_unresponsive", child=child.name, pid=child.process.pid, silent=round(now - since, 1))
            print(
                f"minibus: warning: {child.name} (pid {child.process.pid}) is {child.reason}: killed, to be restarted",
                file=sys.stderr,
                flush=True,
            )
            child.process.kill()  # SIGKILL works on a stopped process too; _check restarts it

    def _on_health(self, msg: Health) -> None:
        if msg.host != self.host:  # a service of another part, on another machine
            return
        for child in self.children:
            if child.process is not None and msg.pid == child.process.pid:
                child.heard_at = time.monotonic()
                if child.state == "starting":
                    child.state = "running"
                return

    def _isolate(self, child: Child, why: str) -> None:
        child.state, child.reason = "failed", f"keeps crashing ({why})"
        names = {spec.name for spec in child.specs}
        if self.clock is not None:
            self.clock.drop(names)
        self.log.error("group_isolated", child=child.name, reason=why)
        print(
            f"minibus: warning: {child.name} keeps crashing ({why}): given up; the robot runs on "
            f"without {', '.join(sorted(names))} (degraded)",
            file=sys.stderr,
            flush=True,
        )

    @property
    def degraded(self) -> bool:
        return any(c.state == "failed" for c in self.children)

    def status(self) -> SupervisorStatus:
        return SupervisorStatus(
            supervisor=self.name,
            host=self.host[:255],
            state="stopping" if self._stop.is_set() else "degraded" if self.degraded else "running",
            groups={
                c.name: GroupState(
                    state=c.state,
                    services=[s.name for s in c.specs],
                    pid=c.process.pid if c.process is not None and c.state != "failed" else None,
                    restarts=c.restarts,
                    reason=c.reason[:300],
                )
                for c in self.children
            },
        )

    def _fail(self, message: str, code: int) -> None:
        if self.error is None:
            self.error, self.exit_code = message, code
            self.log.error("supervisor_giving_up", reason=message)
        self._stop.set()

    def _stop_children(self) -> None:
        grace = self.config.supervisor.stop_grace
        running = [c.process for c in self.children if c.process is not None and c.process.exitcode is None]
        for proc in running:
            proc.terminate()
        waiting.poll(lambda: all(proc.exitcode is not None for proc in running), grace, 0.02)
        for proc in running:
            if proc.exitcode is None:
                self.log.warning("child_killed", pid=proc.pid, grace=grace)
                proc.kill()
                proc.join(2.0)
        lost = [c.name for c in self.children if c.process is not None and c.process.exitcode == EXIT_LOST]
        if lost:  # a child could not keep its work (a failed checkpoint): the run did not end well
            self._fail(f"{', '.join(lost)} could not save its work on the way out (see the error above)", 1)

    # -- run -----------------------------------------------------------------------------
    def request_stop(self) -> None:
        self._stop.set()

    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self.request_stop)
        bus_settings = self.config.bus
        if bus_settings.mode == "embedded":
            self.router = open_session(bus_settings, "router")
        try:
            self.session = open_session(bus_settings, identity=SUPERVISOR)
            # the clock on the router's own session: every tick and acknowledgement one TCP
            # hop shorter; its puts still go through its bus's sender thread, so a stalled
            # child never freezes this loop. With bus.security it keeps the client session:
            # the router's ACL is written for the supervisor's identity.
            self.clock_session = (
                self.router if self.router is not None and bus_settings.security is None else self.session
            )
            self.bus = Bus(self.session, self.config.robot_id, self.vocabulary, log=self.log)
            trust = self.config.trust
            self.bus.max_payload = trust.max_payload  # the summary's traces: steps near the clock's
            self.bus.guard = lambda msg: check(msg, self.clock.step if self.clock else None, trust)
            await self.bus.start()
            self.bus.subscribe(self.bus.keys.health("*"), Health, self._on_health, maxsize=10_000)
            self.bus.declare_queryable(self.bus.keys.supervisor(self.name), self.status)
            for child in self.children:
                self._start(child)
            if self.before_clock is not None:
                await self.before_clock(self)
            if self.run_clock:
                await self._start_clock()
            if self.on_started is not None:
                await self.on_started(self)
            while not self._stop.is_set():
                now = time.monotonic()
                for child in self.children:
                    self._check(child, now)
                if self.clock is not None and self.clock.finished.is_set():
                    if self.clock.error:
                        self._fail(self.clock.error, 1)
                    break
                try:
                    await asyncio.wait_for(self._stop.wait(), 0.05)
                except TimeoutError:
                    pass
            if self.on_finished is not None and self.error is None:
                await self.on_finished(self)
        finally:
            if self.clock is not None:
                try:  # bounded: the children are stopped whatever happens to the clock
                    async with asyncio.timeout(10.0):
                        await self.clock.stop()
                except (TimeoutError, Exception):  # noqa: BLE001
                    self.log.exception("clock_stop_failed")
            await asyncio.to_thread(self._stop_children)
            if self.bus is not None:
                await self.bus.close()
            if self.session is not None:
                self.session.close()
            if self.router is not None:
                self.router.close()
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)
        return self.exit_code

    def wait_for(self) -> dict[int, list[str]]:
        """The stepped services of each phase, for the clock (of every part of the robot)."""
        phases: dict[int, list[str]] = {}
        for child in self.all_children:
            for spec in child.specs:
                if self.phases[spec.name] is None:
                    continue
                names = phases.setdefault(int(self.phases[spec.name]), [])  # ticked even if no one waits
                if self.stepped[spec.name]:
                    names.append(spec.name)
        return phases

    async def _start_clock(self) -> None:
        c = self.config.clock
        params = {
            **c.model_dump(),
            "mode": "sim" if self.sim else "realtime",
            "steps": self.steps,
            "period": self.period,
            "wait_for": self.wait_for(),
            # who may acknowledge together (runner.GroupAcks: a group on one shared
            # session; a secured robot gives each service a session of its own)
            "groups": []
            if self.config.bus.security is not None
            else [[s.name for s in child.specs] for child in self.all_children if len(child.specs) > 1],
        }
        ctx = ServiceContext(
            name="clock",
            robot_id=self.config.robot_id,
            settings=Clock.configure(self.spec, "clock", params),
            bus=self.config.bus,
            vocabulary=self.vocabulary,
            trust=self.config.trust,
            health_period=self.config.supervisor.health_period,
        )
        self.clock = Clock(ctx)
        await self.clock.start(
            Bus(self.clock_session or self.session, self.config.robot_id, self.vocabulary, log=self.clock.log)
        )
