"""Running one service: in a child process of the supervisor, or in-process for tests.

:func:`child_main` is the target of the supervisor's ``spawn`` processes. It opens the
child's own Zenoh session (never inherited across ``fork``), runs the service until
SIGTERM/SIGINT, stops it cleanly and exits 0 (3 if a service could not keep its work on
the way out, e.g. its last checkpoint failed). A configuration error exits 2 without a
restart (nor does any other user error, such as a missing device or a bad model file);
the child also asks Linux to SIGTERM it if the supervisor dies, so no orphan is
left behind. How a service is run (alone, in a group sharing a session and one
acknowledgement per phase, or in one process with all the others) is decided here and
in :mod:`minibus.run.inprocess`, never by the service.
"""

from __future__ import annotations

import asyncio
import ctypes
import os
import signal
import sys
from typing import Any

from minibus.bus import Bus, BusSettings, Sender, open_session
from minibus.bus.schemas import Vocabulary
from minibus.config import imports
from minibus.errors import ConfigError, UserError
from minibus.log import configure, get_logger
from minibus.run import loop as event_loop
from minibus.service import RunOptions, Service, ServiceContext

EXIT_CONFIG = 2
EXIT_LOST = 3  #: the services stopped, but one could not keep its work (e.g. a failed checkpoint)


def built_services(robot) -> dict[str, Service]:
    """Every enabled service of the validated robot spec ``robot``, by name: built, not
    started (``__init__`` does no I/O), for what they declare (the ACL, the catalog)."""
    out: dict[str, Service] = {}
    for spec in robot.runtime.services:
        if spec.enabled:
            cls = imports.load_class(spec.cls, Service, "service class")
            out[spec.name] = cls(
                ServiceContext.of(cls, robot, spec.name, spec.params, robot_id=robot.runtime.robot_id, phase=spec.phase)
            )
    return out


def build_service(spec: dict[str, Any]) -> Service:
    """The service a child's spec names, given only its class's config, built from the
    robot spec the supervisor sends (``spec``: the services of one group share it)."""
    robot = spec["spec"]
    cls = imports.load_class(spec["cls"], Service, "service class")
    ctx = ServiceContext(
        name=spec["name"],
        robot_id=spec["robot_id"],
        settings=cls.configure(robot, spec["name"], spec.get("params", {})),
        bus=BusSettings.model_validate(spec["bus"]),
        vocabulary=Vocabulary(**{k: frozenset(v) for k, v in spec.get("vocabulary", {}).items()}),
        trust=robot.runtime.trust,
        restarts=spec.get("restarts", 0),
        health_period=spec.get("health_period", 1.0),
        phase=spec.get("phase"),
        stepped=spec.get("stepped"),
        seed=spec.get("seed", 0),
        run=RunOptions.of(spec.get("run")),
    )
    return cls(ctx)


async def serve(
    service: Service,
    session=None,
    stop: asyncio.Event | None = None,
    signals: bool = True,
    sender: Sender | None = None,
) -> None:
    """Run ``service`` on ``session`` (opened from its context if ``None``) until ``stop``;
    ``sender``: the session's :class:`~minibus.bus.Sender`, shared with the other services
    of its process."""
    stop = stop or asyncio.Event()
    if signals:
        _stop_on_signals(stop)
    owns = session is None
    if owns:
        session = open_session(service.ctx.bus, identity=service.name)
    bus = Bus(session, service.ctx.robot_id, service.ctx.vocabulary, log=service.log, owns_session=owns, sender=sender)
    try:
        await service.start(bus)
    except BaseException:  # a failed start must not leave subscriptions, tasks or a session behind
        await bus.close()
        raise
    try:
        await stop.wait()
    finally:
        await service.stop()


def _stop_on_signals(stop: asyncio.Event) -> None:
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (NotImplementedError, RuntimeError, ValueError):
            pass


async def serve_all(services: list[Service]) -> None:
    """Run several services in this process (a ``group``) on one shared session.

    Each service keeps its own :class:`Bus` (its own mailbox, counters and token); they
    share the process's Zenoh session, so a message for several of them crosses the
    network once. With ``bus.security`` each service opens a session of its own that
    presents its own identity: the router grants a service its rights, never its group's.

    On the shared session the services also share one :class:`~minibus.bus.Sender` (one
    order for all their puts, one budget of direct puts, one thread) and acknowledge the clock together
    (:class:`GroupAcks`): the services of the group that finish the same phase of a step
    in the same turn of the loop send one ``TickAck`` naming them all, after everything
    each of them published; the clock still counts each service.
    """
    stop = asyncio.Event()
    _stop_on_signals(stop)
    secured = services[0].ctx.bus.security is not None
    session = None if secured else open_session(services[0].ctx.bus)
    try:
        await serve_group(services, session, stop)
    finally:
        if session is not None:
            session.close()


async def serve_group(services: list[Service], session, stop: asyncio.Event) -> None:
    """Run ``services`` until ``stop`` (or until one fails), on ``session`` shared by them
    all (then with one sender and one acknowledgement per phase, see :func:`serve_all`),
    or, when it is ``None``, each on a session of its own."""
    sender = None
    if session is not None and len(services) > 1:
        sender = Sender(services[0].ctx.robot_id, session=session)
        acks = GroupAcks(services)
        for s in services:
            s._acks = acks.add  # the service only calls ack(); how it goes out is the group's
    try:
        tasks = [
            asyncio.create_task(serve(s, session=session, stop=stop, signals=False, sender=sender), name=s.name)
            for s in services
        ]
        await asyncio.wait(tasks, return_when=asyncio.FIRST_EXCEPTION)
        stop.set()
        results = await asyncio.gather(*tasks, return_exceptions=True)
    finally:
        if sender is not None:  # every bus has flushed it on its close (bounded)
            sender.close(0.5)
    for r in results:
        if isinstance(r, BaseException):
            raise r


class GroupAcks:
    """The acknowledgements of the services of one process, sent as one per phase and step.

    :meth:`add` (a service's :meth:`~minibus.service.Service.ack`) notes the service and
    schedules one flush for the next turn of the loop; the flush publishes, per (step,
    phase), a single ``TickAck`` from the first service that acknowledged, naming the
    others in ``also`` (it waits :attr:`DEFER` s, at most :attr:`MAX_DEFER` times, on uvloop
    once up to :attr:`UV_DEFER`, ended by that service's acknowledgement, while another
    service of that phase has not had its tick yet or has messages queued: its sample is
    taken from Zenoh a moment after its neighbours'). The services share one sender, so that acknowledgement goes out
    after everything each of them published before acknowledging. A phase whose
    services finish in different turns gets one acknowledgement per turn: the clock counts
    services, never messages, so nothing is lost and a missing service is still named."""

    MAX_DEFER = 4  #: times a flush waits at most for a member whose tick or message is still coming
    DEFER = 0.0001  #: seconds of each wait
    #: the same on uvloop, whose timers count whole milliseconds (0.1 ms would be no wait at
    #: all): one wait of 1 ms, ended early by the last member's acknowledgement
    UV_MAX_DEFER, UV_DEFER = 1, 0.001

    def __init__(self, services: list[Service]) -> None:
        self.services = services
        self._pending: dict[tuple[int, int], dict[str, Service]] = {}
        self._scheduled = False
        self._deferred = 0
        self._timer: asyncio.TimerHandle | None = None  # a deferred flush
        self.sent = 0  #: acknowledgements published (tests, profiling)

    def add(self, service: Service, step: int) -> None:
        self._pending.setdefault((step, int(service.phase)), {}).setdefault(service.name, service)
        if self._timer is not None and not self._waiting():
            self._timer.cancel()  # the member waited for has acknowledged: no need to wait on
            self._timer = None
            self._scheduled = False
        if not self._scheduled:
            self._scheduled = True
            asyncio.get_running_loop().call_soon(self.flush)

    def _waiting(self) -> bool:
        return any(self._coming(step, phase, done) for (step, phase), done in self._pending.items())

    def _coming(self, step: int, phase: int, done: dict[str, Service]) -> bool:
        """Another stepped service of this phase has not acknowledged ``step`` yet and has
        not had its tick yet, or has messages waiting: what starts or ends its step was
        taken from Zenoh a moment after its neighbours' (each bus has its own subscriber)."""
        return any(
            s.stepped
            and s.phase is not None
            and int(s.phase) == phase
            and s.name not in done
            and s.acked_step < step
            and s.bus is not None
            and (s.last_step < step or s.bus.pending())
            for s in self.services
        )

    def flush(self) -> None:
        self._scheduled = False
        self._timer = None
        loop = asyncio.get_running_loop()
        uv = type(loop).__module__.startswith("uvloop")
        if self._deferred < (self.UV_MAX_DEFER if uv else self.MAX_DEFER) and self._waiting():
            # a little later (the loop waits in select, so the Zenoh thread gets the GIL and
            # posts the neighbour's sample): its acknowledgement then goes with the others
            self._deferred += 1
            self._scheduled = True
            self._timer = loop.call_later(self.UV_DEFER if uv else self.DEFER, self.flush)
            return
        self._deferred = 0
        pending, self._pending = self._pending, {}
        for (step, _phase), group in pending.items():
            # sent by the first member whose bus is still open (a stopping one's closes):
            # the others' acknowledgement must not wait for the clock's resend
            able = [s for s in group.values() if s.bus is not None and s.run_state != "stopping"]
            if not able:
                continue
            first, *rest = able
            first.publish_ack(step, tuple(s.name for s in rest))
            self.sent += 1


def _die_with_parent() -> None:
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def child_main(specs: list[dict[str, Any]]) -> None:
    """Entry point of a supervised child process running one group of services."""
    _die_with_parent()
    first = specs[0]
    configure(first.get("log_level"))
    names = ",".join(s["name"] for s in specs)
    log = get_logger(service=names, robot_id=first["robot_id"], pid=os.getpid())
    try:
        services = [build_service(spec) for spec in specs]
        event_loop.run(serve_all(services))
        lost = [f"{s.name}: {s.lost}" for s in services if s.lost]
        if lost:
            print("\n".join(f"minibus: error: {line}" for line in lost), file=sys.stderr, flush=True)
            sys.exit(EXIT_LOST)
    except ConfigError as exc:
        print(f"minibus: error: {exc}", file=sys.stderr)
        sys.exit(EXIT_CONFIG)
    except UserError as exc:  # a bad model file, a missing device: a restart would not help
        print(f"minibus: error: {names}: {exc}", file=sys.stderr)
        sys.exit(EXIT_CONFIG)
    except KeyboardInterrupt:
        pass
    log.debug("child_exit")
