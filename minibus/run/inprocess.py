"""Every service of a robot in one process, one asyncio loop and one Zenoh session.

``minibus up --sim --in-process`` runs the same service classes as the supervisor's child
processes, on the same key expressions and the real bus API (each service keeps its own
:class:`~minibus.bus.Bus`: its own mailbox, counters, liveliness token and health
queryable), lock-stepped by the same :class:`~minibus.run.clock.Clock`. Only the arrangement
differs: one Zenoh session for everything, so a message between two services never
leaves the process. With the embedded bus that session is the router itself (listening on
``bus.endpoint``), so ``minibus echo`` and ``minibus list`` see the robot from outside.

Input: a robot spec (:class:`InProcess`, one robot or a fleet) or a config (:func:`simulate`,
the Python API). Output: each robot's summary; for a given seed, config and model it is
the multi-process run's, byte for byte (``tests/system/test_inprocess.py``).
Failure: a config mistake fails before anything opens (a ConfigError); a failed run
returns 1 from ``InProcess.run`` (:func:`simulate` raises a RuntimeError naming why)."""

from __future__ import annotations

import asyncio
import copy
import shutil
import signal
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from minibus.bus import Bus, open_session
from minibus.bus.local import LocalHub
from minibus.bus.schemas import Vocabulary
from minibus.config.imports import load_class
from minibus.config.runtime import RuntimeConfig, default_config_path, read_yaml
from minibus.config.spec import RobotSpec
from minibus.errors import UserError
from minibus.log import configure, get_logger
from minibus.observe.summary import SummaryCollector
from minibus.run import loop as event_loop
from minibus.run.clock import Clock
from minibus.service import RunOptions, Service, ServiceContext


def robot_ids(robot_id: str, robots: int) -> list[str]:
    """The ids of a fleet: ``[robot_id]`` alone, else ``robot_id-1`` ... ``robot_id-N``."""
    return [robot_id] if robots == 1 else [f"{robot_id}-{i}" for i in range(1, robots + 1)]


def robot_seed(seed: int, index: int, robots: int) -> int:
    """The seed of robot ``index`` (0-based) of a fleet of ``robots``: the run's seed for a
    lone robot; otherwise an independent stream per robot, derived from the run's seed."""
    if robots == 1:
        return seed
    return int(np.random.SeedSequence(seed, spawn_key=(index,)).generate_state(1, dtype=np.uint32)[0])


def stimulus_actions(spec: RobotSpec) -> dict[str, str]:
    """stimulus -> action of the robot spec's processes (empty without processes)."""
    model = spec.model
    return dict(zip(model.stimulus_names, model.action_names)) if model is not None else {}


@dataclass
class RobotRun:
    """One robot's services, clock and summary collector, sharing a session."""

    robot_id: str
    seed: int
    services: list[Service]
    clock: Clock
    collector: SummaryCollector | None = None
    buses: list[Bus] = field(default_factory=list)


class InProcess:
    """Runs one robot (or a fleet) in this loop on one session.

    Lifecycle: ``InProcess(...)`` configures only (service classes are loaded and their
    params validated, so a config mistake fails before anything opens); ``await run()``
    opens the session, starts every robot's services, then its clock, waits for every
    clock, collects the summaries and stops everything in reverse, session last.

    Fleets: ``robots=N`` runs N robots side by side in the same loop on the same session,
    each with its own robot id (``<robot_id>-1`` ... ``<robot_id>-N``, :func:`robot_ids`),
    so its own key namespace, its own seed (:func:`robot_seed`), its own state directory and
    its own clock.
    """

    def __init__(
        self,
        spec: RobotSpec,
        *,
        sim: bool = True,
        steps: int | None = None,
        period: float | None = None,
        seed: int = 0,
        robots: int = 1,
        run: dict[str, Any] | None = None,
        summary_window: int | None = None,
        on_started: Callable[[InProcess], Any] | None = None,
    ) -> None:
        self.spec = spec  #: the validated robot (its runtime as this run changed it)
        self.config: RuntimeConfig = spec.runtime
        self.vocabulary: Vocabulary = spec.vocabulary
        config, vocabulary = self.config, self.vocabulary
        self.sim, self.steps, self.period, self.seed = sim, steps, period, seed
        self.summary_window = summary_window
        self.on_started = on_started
        self.log = get_logger(service="inprocess", robot_id=config.robot_id)
        self.error: str | None = None
        self.session = None
        self.hub: LocalHub | None = None
        #: robot-steps and wall seconds after every robot's first ``warm_step`` steps
        self.steady: tuple[int, float] | None = None
        self.warm_step = min(20, max(1, (steps or 0) // 5))
        self._stop = asyncio.Event()
        options = run or {}
        self.robots: list[RobotRun] = []
        robot = spec  # validated once; each service is given its own config of it
        ids = robot_ids(config.robot_id, robots)
        for index, rid in enumerate(ids):
            rseed = robot_seed(seed, index, robots)
            state_dir = options.get("state_dir")
            if state_dir is not None and robots > 1:
                state_dir = str(Path(state_dir) / rid)
            opts = RunOptions.of({"sim": sim, **options, "state_dir": state_dir})
            services = []
            for spec in config.services:
                if not spec.enabled:
                    continue
                cls = load_class(spec.cls, Service, "service class")
                ctx = ServiceContext(
                    name=spec.name,
                    robot_id=rid,
                    bus=config.bus,
                    settings=cls.configure(robot, spec.name, copy.deepcopy(spec.params)),
                    vocabulary=vocabulary,
                    trust=config.trust,
                    phase=spec.phase,
                    stepped=spec.stepped,
                    seed=rseed,
                    run=opts,
                    health_period=config.supervisor.health_period,
                )
                services.append(cls(ctx))
            wait: dict[int, list[str]] = {}
            for service in services:
                if service.phase is not None:  # ticked even if no one waits
                    names = wait.setdefault(int(service.phase), [])
                    if service.stepped:
                        names.append(service.name)
            c = config.clock
            # the robots share one loop: a phase may wait behind every other robot's work, so
            # the wait before a tick is re-sent grows with the fleet (in one process nothing
            # is lost on the way; a re-sent tick would only add work)
            params = {
                **c.model_dump(),
                "mode": "sim" if sim else "realtime",
                "steps": steps,
                "period": period,
                "ack_timeout": c.ack_timeout * robots,
                "startup_timeout": c.startup_timeout * robots,
                "wait_for": wait,
            }
            clock = Clock(
                ServiceContext(
                    name="clock",
                    robot_id=rid,
                    bus=config.bus,
                    settings=Clock.configure(robot, "clock", params),
                    vocabulary=vocabulary,
                    trust=config.trust,
                    health_period=config.supervisor.health_period,
                )
            )
            self.robots.append(RobotRun(rid, rseed, services, clock))

    def request_stop(self) -> None:
        self._stop.set()

    async def run(self) -> int:
        """Run until every clock has finished (or a stop is requested); 0, or 1 on error."""
        loop = asyncio.get_running_loop()
        signals = []
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, self.request_stop)
                signals.append(sig)
            except (NotImplementedError, RuntimeError, ValueError):  # not the main thread
                pass
        settings = self.config.bus
        self.session = open_session(settings, "router" if settings.mode == "embedded" else "service")
        self.hub = LocalHub(self.session)  # the services' messages to each other never go through Zenoh
        started: list[tuple[RobotRun, Service]] = []
        try:
            for robot in self.robots:
                bus = self._new_bus(robot.robot_id, self.log.bind(robot_id=robot.robot_id))
                await bus.start()
                robot.buses.append(bus)
                robot.collector = SummaryCollector(bus, stimulus_actions(self.spec), window=self.summary_window)
                robot.collector.start()
                for service in robot.services:
                    await service.start(self._bus(robot, service))
                    started.append((robot, service))
            for robot in self.robots:
                await robot.clock.start(self._bus(robot, robot.clock))
                started.append((robot, robot.clock))
            if self.on_started is not None:
                result = self.on_started(self)
                if asyncio.iscoroutine(result):
                    await result
            steady = asyncio.ensure_future(self._watch_steady())
            finished = [asyncio.ensure_future(r.clock.finished.wait()) for r in self.robots]
            stop = asyncio.ensure_future(self._stop.wait())
            try:
                pending = set(finished)
                while pending and not self._stop.is_set():
                    _, pending = await asyncio.wait(pending | {stop}, return_when=asyncio.FIRST_COMPLETED)
                    pending.discard(stop)
            finally:
                for task in (*finished, stop, steady):
                    task.cancel()
            if self._stop.is_set():  # stopped early: tick no more, so that what is in flight settles
                for robot in self.robots:
                    await robot.clock.halt()
            errors = [
                f"{r.robot_id}: {r.clock.error}" if len(self.robots) > 1 else r.clock.error
                for r in self.robots
                if r.clock.error
            ]
            if errors:
                self.error = "; ".join(errors)
            else:
                try:
                    await self._drain_collectors()
                except TimeoutError:  # the summary is then of what came in: say so, never a traceback
                    self.log.warning("summary_incomplete", reason="messages still in flight after 5 s")
        finally:
            for robot, service in reversed(started):
                try:
                    async with asyncio.timeout(10.0):
                        await service.stop()
                except (TimeoutError, Exception):  # noqa: BLE001 - the others still stop
                    self.log.exception("service_stop_failed", service=service.name, robot_id=robot.robot_id)
            for robot in self.robots:
                for bus in robot.buses:
                    await bus.close()
            if self.hub is not None:
                self.hub.close()
            if self.session is not None and not self.session.is_closed():
                self.session.close()
            for sig in signals:
                loop.remove_signal_handler(sig)
        return 1 if self.error else 0

    async def _watch_steady(self) -> None:
        """Time the steps after the first ``warm_step`` of every robot (the first steps
        declare every publisher, which costs more the more robots share the session)."""
        loop = asyncio.get_running_loop()
        while not all(r.clock.step >= self.warm_step for r in self.robots):
            await asyncio.sleep(0.005)
        t0, done0 = loop.time(), sum(r.clock.step for r in self.robots)
        while not all(r.clock.finished.is_set() for r in self.robots):
            await asyncio.sleep(0.005)
        self.steady = (sum(r.clock.step for r in self.robots) - done0, loop.time() - t0)

    async def _drain_collectors(self, timeout: float = 5.0) -> None:
        """Wait until each collector has taken in its robot's last step."""
        for robot in self.robots:
            if robot.collector is not None and robot.clock.step:
                if not await robot.collector.wait_for_step(robot.clock.step - 1, timeout):
                    self.log.warning(
                        "summary_incomplete",
                        robot_id=robot.robot_id,
                        reason=f"the state of step {robot.clock.step - 1} never came",
                    )
        async with asyncio.timeout(timeout):
            while any(bus.pending() for robot in self.robots for bus in robot.buses):
                await asyncio.sleep(0)

    def _bus(self, robot: RobotRun, service: Service) -> Bus:
        return self._new_bus(robot.robot_id, service.log)

    def _new_bus(self, robot_id: str, log) -> Bus:
        bus = Bus(self.session, robot_id, self.vocabulary, log=log)
        # on the process's own router a put cannot stall on a network link: put from the
        # loop's thread (no sender thread; delivery then skips the self-pipe)
        bus.publish_thread = self.config.bus.mode != "embedded"
        bus.hub = self.hub
        return bus

    def summaries(self) -> dict[str, dict]:
        """Each robot's summary (see :mod:`minibus.observe.summary`), by robot id, once run."""
        out = {}
        for robot in self.robots:
            steps = robot.clock.step
            if robot.collector is not None and steps:
                out[robot.robot_id] = robot.collector.summary(steps, robot.seed)
        return out

    @property
    def elapsed(self) -> float | None:
        """Wall seconds of the lock-stepped steps (the slowest robot's)."""
        times = [r.clock.elapsed for r in self.robots if r.clock.elapsed is not None]
        return max(times) if times else None


def simulate(
    steps: int,
    *,
    seed: int = 0,
    config: str | Path | dict | None = None,
    model: str | Path | None = None,
    robots: int = 1,
    endpoint: str | None = None,
    state_dir: str | Path | None = None,
    overrides: Callable[[dict], None] | None = None,
    log_level: str | None = "warning",
) -> dict:
    """Run a robot (or ``robots`` robots) lock-stepped for ``steps`` steps in this process;
    return its summary (a fleet: a dict of summaries by robot id).

    ``config``: a path or an already loaded mapping (default ``config/robot.yaml``);
    ``overrides(raw)`` may edit a copy of the mapping first. ``endpoint`` (default: a free
    loopback port) is where the session listens. ``state_dir`` (default: a temporary
    directory, removed) is where the dopamine engine checkpoints. Logging is configured
    once per process (``log_level`` unless it already was; ``None`` leaves it alone).

    For experiments::

        from minibus.run.inprocess import simulate
        summary = simulate(steps=300, seed=1)          # config/robot.yaml, a fresh robot
        summary = simulate(steps=300, config="my.yaml", model="model.npz", robots=3)
    """
    if log_level is not None:
        configure(log_level)
    if isinstance(config, dict):
        raw = copy.deepcopy(config)
    else:
        raw = read_yaml(Path(config) if config is not None else default_config_path())
    if overrides is not None:
        overrides(raw)
    spec = RobotSpec.from_mapping(raw)
    runtime = spec.runtime.model_copy(deep=True)
    if runtime.bus.mode == "embedded":
        if endpoint is None:
            from minibus.run.endpoints import free_port

            endpoint = f"tcp/127.0.0.1:{free_port()}"
        runtime.bus = runtime.bus.model_copy(update={"endpoint": endpoint})
    if model is not None and not Path(model).is_file():
        raise UserError(f"model file {model} does not exist")
    temp = state_dir is None
    state = Path(tempfile.mkdtemp(prefix="minibus-state-")) if temp else Path(state_dir)
    try:
        run = InProcess(
            spec.with_runtime(runtime),
            sim=True,
            steps=steps,
            seed=seed,
            robots=robots,
            run={
                "state_dir": str(state.resolve()),
                "temporary_state": temp,
                "model": str(Path(model).resolve()) if model else None,
            },
        )
        code = event_loop.run(run.run())
        if code != 0:
            raise RuntimeError(run.error or "the in-process run failed")
        summaries = run.summaries()
    finally:
        if temp:
            shutil.rmtree(state, ignore_errors=True)
    return summaries[runtime.robot_id] if robots == 1 else summaries
