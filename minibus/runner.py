"""Running one service: in a child process of the supervisor, or in-process for tests.

:func:`child_main` is the target of the supervisor's ``spawn`` processes. It opens the
child's own Zenoh session (never inherited across ``fork``), runs the service until
SIGTERM/SIGINT, stops it cleanly and exits 0 (3 if a service could not keep its work on
the way out, e.g. its last checkpoint failed). A configuration error exits 2 without a
restart (nor does any other user error, such as a missing device or a bad model file);
the child also asks Linux to SIGTERM it if the supervisor dies, so no orphan is
left behind.
"""

from __future__ import annotations

import asyncio
import ctypes
import os
import signal
import sys
from typing import Any

from minibus import imports
from minibus.bus import Bus, BusSettings, open_session
from minibus.errors import ConfigError, UserError
from minibus.log import configure, get_logger
from minibus.schemas import Vocabulary
from minibus.service import Service, ServiceContext

EXIT_CONFIG = 2
EXIT_LOST = 3  #: the services stopped, but one could not keep its work (e.g. a failed checkpoint)


def load_class(path: str) -> type[Service]:
    """The :class:`Service` class a config names as ``"package.module:ClassName"``."""
    return imports.load_class(path, Service, "service class")


def build_service(spec: dict[str, Any]) -> Service:
    """The service a child's spec names, given only its class's narrowed settings of the
    robot spec (validated once per process: the services of one group share it)."""
    from minibus.spec import spec_of

    robot = spec_of(spec.get("config", {}))
    cls = load_class(spec["cls"])
    params = spec.get("params", {})
    ctx = ServiceContext(
        name=spec["name"], robot_id=spec["robot_id"], params=params,
        bus=BusSettings.model_validate(spec["bus"]),
        vocabulary=Vocabulary(**{k: frozenset(v) for k, v in spec.get("vocabulary", {}).items()}),
        settings=cls.settings_of(robot, spec["name"], params), trust=robot.runtime.trust,
        restarts=spec.get("restarts", 0),
        health_period=spec.get("health_period", 1.0), phase=spec.get("phase"), seed=spec.get("seed", 0),
        run=spec.get("run", {}))
    return cls(ctx)


async def serve(service: Service, session=None, stop: asyncio.Event | None = None,
                signals: bool = True) -> None:
    """Run ``service`` on ``session`` (opened from its context if ``None``) until ``stop``."""
    stop = stop or asyncio.Event()
    if signals:
        _stop_on_signals(stop)
    owns = session is None
    if owns:
        session = open_session(service.ctx.bus, identity=service.name)
    bus = Bus(session, service.ctx.robot_id, service.ctx.vocabulary, log=service.log, owns_session=owns)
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
    """
    stop = asyncio.Event()
    _stop_on_signals(stop)
    secured = services[0].ctx.bus.security is not None
    session = None if secured else open_session(services[0].ctx.bus)
    try:
        tasks = [asyncio.create_task(serve(s, session=session, stop=stop, signals=False), name=s.name)
                 for s in services]
        await asyncio.wait(tasks, return_when=asyncio.FIRST_EXCEPTION)
        stop.set()
        results = await asyncio.gather(*tasks, return_exceptions=True)
    finally:
        if session is not None:
            session.close()
    for r in results:
        if isinstance(r, BaseException):
            raise r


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
        asyncio.run(serve_all(services))
        lost = [f"{s.name}: {s.exit_error}" for s in services if s.exit_error]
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
