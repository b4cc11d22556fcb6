"""Run services against real, in-process Zenoh sessions on loopback (functional tests).

Inputs: a :class:`Router` (an embedded router on ``tcp/127.0.0.1:<free port>``, multicast
scouting off); :class:`ServiceHarness` runs each service on a client session of its own
and gives the test a probe :class:`~minibus.bus.Bus`::

    async with Router() as router, ServiceHarness(router) as h:
        heard = await h.record(h.keys.expression(), Expression)   # before the publisher starts
        await h.start(h.service(Talker, "talker"), h.service(Listener, "listener"))
        h.tick(Tick(step=0, t=0.0, dt=1.0, mode="sim"))   # on clock/tick/<its phase>
        (key, msg), = await heard.wait_for(1, timeout=2.0)

Outputs: what a :class:`Recorder` heard, as ``(key, msg)``. Failures: every wait is bounded
and fails with an ``AssertionError`` saying what was expected and seen. Leaving the
``async with`` stops every service and closes every bus and session, router last.
"""

from __future__ import annotations

import asyncio
import itertools
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import zenoh

from minibus.bus import Bus, BusSettings, open_session, waiting
from minibus.bus.keys import Keys
from minibus.bus.schemas import Message, Vocabulary
from minibus.errors import UserError
from minibus.run.endpoints import free_port  # re-exported: the tests' one free port
from minibus.run.runner import serve
from minibus.service import RunOptions, Service, ServiceContext

if TYPE_CHECKING:
    from minibus.config.spec import RobotSpec

M = TypeVar("M", bound=Message)
S = TypeVar("S", bound=Service)

#: Zenoh config entries for test sessions: no 500 ms scouting delay when a router opens.
TEST_ZENOH: dict[str, Any] = {"scouting/delay": 0}

_arrival = itertools.count()  # shared by every Recorder: the probe-side arrival order


def context(
    service: type[Service],
    name: str,
    params: dict[str, Any] | None = None,
    config: dict[str, Any] | RobotSpec | None = None,
    **kw: Any,
) -> ServiceContext:
    """A :class:`ServiceContext` for a ``service`` class: its config built from ``params``
    on the spec of ``config`` (a robot config mapping or a validated
    :class:`~minibus.config.spec.RobotSpec`; default: an empty one), that spec's
    vocabulary and trust bounds; ``run`` may be a mapping (``kw``: the others)."""
    from minibus.config.spec import RobotSpec, spec_of

    if isinstance(kw.get("run"), dict):
        kw["run"] = RunOptions.of(kw["run"])
    spec = config if isinstance(config, RobotSpec) else spec_of(config if config is not None else {})
    return ServiceContext.of(service, spec, name, params, **kw)


def service(
    cls: type[S],
    name: str,
    params: dict[str, Any] | None = None,
    config: dict[str, Any] | RobotSpec | None = None,
    **kw: Any,
) -> S:
    """An instance of ``cls`` built on :func:`context` (no bus: nothing is started)."""
    return cls(context(cls, name, params, config, **kw))


class Router:
    """An embedded Zenoh router on loopback, and the client sessions connected to it.

    ``Router()`` picks a free port; :meth:`open` (or ``with`` / ``async with``) starts it.
    :meth:`session` opens a client session with an explicit ``connect`` endpoint and
    :meth:`bus` a started :class:`Bus` on one; :meth:`close` closes them all, router last.
    """

    def __init__(
        self,
        port: int | None = None,
        *,
        robot_id: str = "mini",
        vocabulary: Vocabulary | None = None,
        security: str | None = None,
        probe_identity: str = "supervisor",
    ) -> None:
        self.security = security  # a `minibus security init` directory: mutual TLS (or passwords) and ACL
        self.probe_identity = probe_identity  # who the probe and sessions opened without an identity are
        self._fixed_port = port
        self.port = port
        self.robot_id = robot_id
        self.vocabulary = vocabulary or Vocabulary()
        self._router: zenoh.Session | None = None
        self._sessions: list[zenoh.Session] = []
        self._buses: list[Bus] = []

    @property
    def endpoint(self) -> str:
        return self.client_settings().connect[0]

    def router_settings(self) -> BusSettings:
        return BusSettings(
            mode="embedded",
            endpoint=f"tcp/127.0.0.1:{self.port}",
            router_zenoh=dict(TEST_ZENOH),
            security=self.security,
        )

    def client_settings(self) -> BusSettings:
        """Settings of a client session of this router (explicit endpoint, no multicast)."""
        return BusSettings(
            mode="client", connect=[f"tcp/127.0.0.1:{self.port}"], zenoh=dict(TEST_ZENOH), security=self.security
        )

    def open(self) -> Router:
        if self._router is not None:
            return self
        attempts = 1 if self._fixed_port else 3  # a free port can be taken before we bind it
        for attempt in range(attempts):
            if not self._fixed_port:
                self.port = free_port()
            try:
                self._router = open_session(self.router_settings(), "router")
                return self
            except UserError:
                if attempt == attempts - 1:
                    raise
        return self

    def session(self, identity: str | None = None) -> zenoh.Session:
        """A new client session connected to this router, presenting ``identity`` if the
        router is secured (default ``probe_identity``); closed by :meth:`close`."""
        if self._router is None:
            raise RuntimeError("Router.open() first")
        session = open_session(self.client_settings(), identity=identity or self.probe_identity)
        self._sessions.append(session)
        return session

    async def bus(self, *, robot_id: str | None = None, vocabulary: Vocabulary | None = None) -> Bus:
        """A started :class:`Bus` on a new client session; closed by :meth:`aclose`."""
        bus = Bus(self.session(), robot_id or self.robot_id, self.vocabulary if vocabulary is None else vocabulary)
        await bus.start()
        self._buses.append(bus)
        return bus

    async def aclose(self) -> None:
        """Close every bus (in the running loop), then :meth:`close`."""
        for bus in reversed(self._buses):
            await bus.close()
        self._buses.clear()
        self.close()

    def close(self) -> None:
        """Close every client session, then the router. Safe to call twice."""
        for session in reversed(self._sessions):
            if not session.is_closed():
                session.close()
        self._sessions.clear()
        if self._router is not None:
            self._router.close()
            self._router = None

    def __enter__(self) -> Router:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    async def __aenter__(self) -> Router:
        return self.open()

    async def __aexit__(self, *exc) -> None:
        await self.aclose()


class Recorder(Generic[M]):
    """Records every valid ``model`` published on ``key`` (a key expression) as ``(key, msg)``.

    Create it with :meth:`ServiceHarness.record` (or ``await Recorder(bus, key, model).start()``)
    *before* starting what publishes, so nothing is missed.
    """

    def __init__(self, bus: Bus, key: str, model: type[M]) -> None:
        self.bus, self.key, self.model = bus, key, model
        self.items: list[tuple[str, M]] = []
        self.arrivals: list[int] = []  # probe-side arrival numbers, see :func:`merged`
        self._changed = asyncio.Event()
        self._sub = None

    async def start(self) -> Recorder[M]:
        self._sub = self.bus.subscribe(self.key, self.model, self._on_msg, with_key=True)
        await sync(self.bus)
        return self

    def _on_msg(self, msg: M, key: str) -> None:
        self.items.append((key, msg))
        self.arrivals.append(next(_arrival))
        self._changed.set()

    @property
    def messages(self) -> list[M]:
        return [msg for _, msg in self.items]

    def __len__(self) -> int:
        return len(self.items)

    def clear(self) -> None:
        self.items.clear()
        self.arrivals.clear()

    async def wait_for(self, n: int, timeout: float = 2.0) -> list[tuple[str, M]]:
        """Wait until at least ``n`` messages were recorded; return them all."""
        return await self.wait_until(lambda msgs: len(msgs) >= n, timeout, f"at least {n} message(s)")

    async def wait_until(
        self, predicate: Callable[[list[M]], Any], timeout: float = 2.0, what: str | None = None
    ) -> list[tuple[str, M]]:
        """Wait until ``predicate(messages)`` is true; return every ``(key, msg)`` recorded.

        Raises ``AssertionError`` naming the key, the expectation and the last messages
        seen if it is still false after ``timeout`` seconds.
        """
        if not await waiting.until(lambda: predicate(self.messages), timeout, self._changed):
            seen = [m.model_dump() for m in self.messages[-5:]]
            raise AssertionError(
                f"{self.key}: expected {what or getattr(predicate, '__name__', 'predicate')} "
                f"within {timeout}s; got {len(self.items)} message(s), last: {seen}"
            )
        return list(self.items)

    def close(self) -> None:
        if self._sub is not None:
            self._sub.close()
            self._sub = None


def merged(*recorders: Recorder) -> list[tuple[str, Message]]:
    """Every item of ``recorders`` in the order the probe received them."""
    rows = [(seq, item) for rec in recorders for seq, item in zip(rec.arrivals, rec.items)]
    return [item for _, item in sorted(rows, key=lambda row: row[0])]


async def sync(bus: Bus, timeout: float = 1.0) -> None:
    """Round trip to the router so that declarations made on ``bus`` have reached it."""
    await bus.alive(bus.keys.alive("__sync__"), timeout=timeout)


async def routed(bus: Bus | zenoh.Session, key: str, timeout: float = 5.0) -> None:
    """Wait until the session of ``bus`` (a :class:`Bus` or a Zenoh session) knows a
    subscriber of another session matching ``key`` (Zenoh's matching status): from then on
    what it publishes on ``key`` reaches one. A put made before the route exists is lost,
    silently; this is the condition to wait for instead of a pause."""
    session = bus.session if isinstance(bus, Bus) else bus
    watch = session.declare_publisher(key, allowed_destination=zenoh.Locality.REMOTE)
    try:
        await wait_until(lambda: watch.matching_status.matching, timeout, f"a subscriber of {key!r}")
    finally:
        watch.undeclare()


async def alive_keys(bus: Bus, expected: list[str], key: str | None = None, timeout: float = 1.0) -> list[str]:
    """:meth:`Bus.alive` (``alive/*`` by default), asked again until it answers ``expected``
    (sorted) or ``timeout`` passes; returns the last answer. A liveliness get issued right
    after a token appeared or vanished can still answer with the previous state."""
    got: list[str] = []

    async def answered() -> bool:
        got[:] = sorted(await bus.alive(key or bus.keys.alive("*"), timeout=min(timeout, 0.5)))
        return got == sorted(expected)

    await waiting.until(answered, timeout, interval=0.02)
    return got


def _timed_out(timeout: float, what: str, seen: Callable[[], Any] | None) -> AssertionError:
    return AssertionError(
        f"timed out after {timeout} s waiting for {what}" + (f"; seen: {seen()!r}" if seen is not None else "")
    )


async def wait_until(
    cond: Callable[[], Any],
    timeout: float,
    what: str,
    *,
    event: asyncio.Event | None = None,
    seen: Callable[[], Any] | None = None,
    interval: float | None = None,
) -> Any:
    """Wait in the loop until ``cond()`` is true and return its value; after ``timeout``
    seconds fail with an ``AssertionError`` that says ``what`` was waited for and, with
    ``seen``, what there was instead. ``event``: wake when it is set (see
    :func:`minibus.bus.waiting.until`); ``cond`` may be a coroutine function."""
    value = await waiting.until(cond, timeout, event, interval=interval)
    if not value:
        raise _timed_out(timeout, what, seen)
    return value


def poll_until(
    cond: Callable[[], Any], timeout: float, what: str, *, seen: Callable[[], Any] | None = None, interval: float = 0.05
) -> Any:
    """:func:`wait_until` outside the loop (subprocesses, threads): checks every ``interval``."""
    value = waiting.poll(cond, timeout, interval)
    if not value:
        raise _timed_out(timeout, what, seen)
    return value


class _Running:
    def __init__(self, service: Service, session: zenoh.Session, stop: asyncio.Event, task: asyncio.Task) -> None:
        self.service, self.session, self.stop, self.task = service, session, stop, task


class ServiceHarness:
    """Runs services on their own client sessions and gives the test a probe :class:`Bus`.

    ``async with ServiceHarness(router) as h`` opens the probe (``h.probe``, robot
    ``robot_id``, vocabulary ``vocabulary``) and watches liveliness tokens. Then:

    - ``await h.record(key, Model)`` -> a started :class:`Recorder` on the probe;
    - ``await h.start(*services)`` runs each with :func:`minibus.run.runner.serve` on a new
      session and returns once every ``alive/<name>`` token is visible;
    - ``h.publish(key, msg)`` / ``h.publish_raw(key, payload)`` script inputs;
    - ``await h.stop(service)`` stops one service early (e.g. to see its token go).

    Leaving it stops every service (each within ``stop_timeout``), closes recorders, the
    probe and every session it opened. Pass ``router=None`` to own a private router.
    """

    def __init__(
        self,
        router: Router | None = None,
        *,
        robot_id: str = "mini",
        vocabulary: Vocabulary | None = None,
        startup_timeout: float = 5.0,
        stop_timeout: float = 5.0,
    ) -> None:
        self._owns_router = router is None
        self.router = router or Router(robot_id=robot_id, vocabulary=vocabulary)
        self.robot_id = robot_id
        self.vocabulary = vocabulary or Vocabulary()
        self.keys = Keys(robot_id)
        self.startup_timeout, self.stop_timeout = startup_timeout, stop_timeout
        self.probe: Bus | None = None
        self.alive: set[str] = set()  # names of services whose token is visible now
        self._alive_changed = asyncio.Event()
        self._running: list[_Running] = []
        self._recorders: list[Recorder] = []

    # -- setup -------------------------------------------------------------------------
    def context(
        self,
        service: type[Service],
        name: str,
        params: dict[str, Any] | None = None,
        config: dict[str, Any] | None = None,
        **kw: Any,
    ) -> ServiceContext:
        """:func:`context` on this harness's robot, vocabulary and router."""
        kw.setdefault("health_period", 0.1)
        return context(
            service,
            name,
            params,
            config,
            robot_id=self.robot_id,
            bus=self.router.client_settings(),
            vocabulary=self.vocabulary,
            **kw,
        )

    def service(
        self,
        service: type[S],
        name: str,
        params: dict[str, Any] | None = None,
        config: dict[str, Any] | None = None,
        **kw: Any,
    ) -> S:
        """An instance of ``service`` built on :meth:`context` (not started)."""
        return service(self.context(service, name, params, config, **kw))

    async def __aenter__(self) -> ServiceHarness:
        self.router.open()
        try:
            self.probe = await self.router.bus(robot_id=self.robot_id, vocabulary=self.vocabulary)
            self.probe.subscribe_liveliness(self.keys.alive("*"), self._on_alive)
            await sync(self.probe)
        except BaseException:
            await self.aclose()
            raise
        return self

    async def __aexit__(self, exc_type, exc, tb) -> None:
        problems = await self.aclose()
        if problems and exc_type is None:
            raise AssertionError("; ".join(problems))

    def _on_alive(self, key: str, alive: bool) -> None:
        name = self.keys.service_of(key, "alive")
        (self.alive.add if alive else self.alive.discard)(name)
        self._alive_changed.set()

    # -- inputs and outputs --------------------------------------------------------------
    async def record(self, key: str, model: type[M]) -> Recorder[M]:
        """A started :class:`Recorder` of ``model`` on ``key``, closed with the harness."""
        rec = await Recorder(self._probe(), key, model).start()
        self._recorders.append(rec)
        return rec

    def publish(self, key: str, msg: Message) -> None:
        self._probe().publish(key, msg)

    def publish_raw(self, key: str, payload: bytes | str) -> None:
        self._probe().publish_raw(key, payload)

    def tick(self, tick: Message) -> None:
        """Publish a ``Tick`` as the clock would: on the key of its phase."""
        self._probe().publish(self.keys.clock_tick(tick.phase), tick)

    # -- services ------------------------------------------------------------------------
    async def start(self, *services: Service, timeout: float | None = None) -> None:
        """Run each service on its own session; return once all their tokens are visible.

        A service whose start fails re-raises its error here; one that does not come
        up within ``timeout`` (default ``startup_timeout``) fails with ``AssertionError``.
        """
        timeout = self.startup_timeout if timeout is None else timeout
        started = []
        for service in services:
            stop = asyncio.Event()
            session = self.router.session(identity=service.name)
            task = asyncio.get_running_loop().create_task(
                serve(service, session, stop, signals=False), name=f"serve-{service.name}"
            )
            run = _Running(service, session, stop, task)
            self._running.append(run)
            started.append(run)
        await self._wait_alive(started, timeout)

    async def _wait_alive(self, runs: list[_Running], timeout: float) -> None:
        names = {run.service.name for run in runs}
        up = await waiting.until(
            lambda: names <= self.alive or any(run.task.done() for run in runs),
            timeout,
            self._alive_changed,
            interval=0.05,
        )  # a task that ends sets no event
        for run in runs:
            if run.task.done() and not names <= self.alive:
                for other in runs:  # stopped here, so that leaving the harness does not report them again
                    self._running.remove(other)
                    await self._stop(other)
                exc = None if run.task.cancelled() else run.task.exception()
                raise AssertionError(f"service {run.service.name!r} exited while starting: {exc!r}") from exc
        if not up:
            raise AssertionError(
                f"services {sorted(names - self.alive)} not alive within {timeout}s (alive: {sorted(self.alive)})"
            )

    async def wait_gone(self, name: str, timeout: float = 2.0) -> None:
        """Wait until the token of service ``name`` has disappeared."""
        if not await waiting.until(lambda: name not in self.alive, timeout, self._alive_changed):
            raise AssertionError(f"service {name!r} still alive after {timeout}s")

    async def stop(self, service: Service) -> None:
        """Stop one running service and close its session."""
        for run in list(self._running):
            if run.service is service:
                self._running.remove(run)
                problem = await self._stop(run)
                if problem:
                    raise AssertionError(problem)
                return
        raise ValueError(f"service {service.name!r} is not running in this harness")

    async def _stop(self, run: _Running) -> str | None:
        problem = None
        run.stop.set()
        try:
            await asyncio.wait_for(asyncio.shield(run.task), self.stop_timeout)
        except TimeoutError:
            problem = f"service {run.service.name!r} did not stop within {self.stop_timeout}s"
            run.task.cancel()
            await asyncio.gather(run.task, return_exceptions=True)
        except Exception as exc:  # noqa: BLE001 - reported, after everything is closed
            problem = f"service {run.service.name!r} failed: {exc!r}"
        if not run.session.is_closed():
            run.session.close()
        return problem

    async def aclose(self) -> list[str]:
        """Stop every service (last started first), close recorders, probe and sessions."""
        problems = []
        while self._running:
            problem = await self._stop(self._running.pop())
            if problem:
                problems.append(problem)
        for rec in self._recorders:
            rec.close()
        self._recorders.clear()
        if self._owns_router:
            await self.router.aclose()
        elif self.probe is not None:
            await self.probe.close()
        self.probe = None
        return problems

    def _probe(self) -> Bus:
        if self.probe is None:
            raise RuntimeError("use `async with ServiceHarness(...)` first")
        return self.probe
