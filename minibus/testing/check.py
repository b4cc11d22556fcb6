"""``check_service``: the checks a service author runs in CI, like Gymnasium's ``check_env``.

Inputs: a service class, a robot spec (object, path, mapping or ``None``), its name and
params (default: the spec's entry), ``steps`` ticks of its phase in sim mode, a ``seed``,
and ``inputs``: what others publish in each step (by step, ``inputs(step, tick)``, or
:func:`recorded_inputs`), rows sent after the step's tick (or around it, where they hold it).
It is built and run twice, on a memory bus. Checks: it builds; starts with its liveliness
token, stops without it, no task left, its work kept (no ``WorkLost``); uses only keys
``topics()`` declares, none of another's clock/health/topics keys nor ticks; publishes valid
messages, any ``TickAck`` in its own name; a stepped one acknowledges each tick once (again
per repeat of its ``QoS.STEP`` message), another never; no handler or tick fails or holds
the loop over ``timeout``; both runs publish the same messages in the same order.
Outputs: a :class:`CheckReport` of the first run's publications, step by step.
Failures: :class:`ServiceCheckError` (an ``AssertionError``) naming the check and what was seen.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
from pydantic import TypeAdapter

from minibus.bus.keys import WILD
from minibus.bus.mailbox import BusStats
from minibus.bus.schemas import Message, Tick, TickAck
from minibus.config.spec import RobotSpec
from minibus.service import Service
from minibus.testing.build import build_service, declared_publications, is_stepped, load_spec, tick_phase
from minibus.testing.memory import MemoryHub, Published

__all__ = ["CheckReport", "Inputs", "ServiceCheckError", "check_service", "check_service_async", "recorded_inputs"]

#: what the other services publish in each step: by step, or ``inputs(step, tick)``; a row
#: on the service's own tick key places its tick there (its message is not used)
Row = tuple[str, Message | None]
Inputs = Sequence[Iterable[Row]] | Callable[[int, Tick | None], Iterable[Row]]


class ServiceCheckError(AssertionError):
    """A check of :func:`check_service` failed: ``check`` names it, the message says what was seen."""

    def __init__(self, check: str, service: str, message: str) -> None:
        self.check = check
        self.service = service
        super().__init__(f"check_service({service}): {check}: {message}")


@dataclass
class CheckReport:
    """What a checked service did in its first run."""

    name: str
    phase: int | None
    stepped: bool
    declared: tuple[str, ...]
    steps: list[list[Published]] = field(default_factory=list)  #: its publications, per step
    stats: BusStats = field(default_factory=BusStats)  #: its bus's counters (rejected, dropped, ...)

    def published(self, key: str | None = None) -> list[Published]:
        """Every publication (on keys ``key`` includes, if given), in order."""
        rows = [p for step in self.steps for p in step]
        if key is None:
            return rows
        expr = zenoh.KeyExpr(key)
        return [p for p in rows if expr.includes(zenoh.KeyExpr(p.key))]


def check_service(
    cls: type[Service],
    spec: RobotSpec | str | Path | dict[str, Any] | None = None,
    params: dict[str, Any] | None = None,
    *,
    name: str | None = None,
    steps: int = 5,
    seed: int = 0,
    inputs: Inputs | None = None,
    timeout: float = 5.0,
    state_dir: str | Path | None = None,
) -> CheckReport:
    """Run the checks (module docstring) in a new event loop (:func:`check_service_async`
    from a coroutine). ``state_dir``: run ``n`` keeps its state in ``state_dir/run-<n>``
    (by default the service has none); ``timeout``: seconds for start, stop and each step."""
    from minibus.run import loop as event_loop

    try:
        asyncio.get_running_loop()
    except RuntimeError:
        pass
    else:
        raise RuntimeError(
            "check_service() starts a loop of its own: from a coroutine, await check_service_async(...) instead"
        )
    return event_loop.run(
        check_service_async(
            cls, spec, params, name=name, steps=steps, seed=seed, inputs=inputs, timeout=timeout, state_dir=state_dir
        )
    )


async def check_service_async(
    cls: type[Service],
    spec: RobotSpec | str | Path | dict[str, Any] | None = None,
    params: dict[str, Any] | None = None,
    *,
    name: str | None = None,
    steps: int = 5,
    seed: int = 0,
    inputs: Inputs | None = None,
    timeout: float = 5.0,
    state_dir: str | Path | None = None,
) -> CheckReport:
    """:func:`check_service` in the running loop."""
    robot = load_spec(spec)
    runs = []
    for n in (1, 2):  # each run from a fresh state: the second must not resume the first
        run = {"state_dir": str(Path(state_dir) / f"run-{n}")} if state_dir is not None else {}
        runs.append(await _run(cls, robot, name, params, steps, seed, inputs, timeout, run))
    _same(*runs)
    return runs[0]


def _step_inputs(inputs: Inputs | None, step: int, tick: Tick | None) -> list[Row]:
    if inputs is None:
        return []
    if callable(inputs):
        return list(inputs(step, tick) or ())
    return list(inputs[step]) if step < len(inputs) else []


def _show(p: Published, limit: int = 300) -> str:
    text = p.payload.decode(errors="replace")
    return f"{p.key} {text[:limit]}{'...' if len(text) > limit else ''}"


async def _run(
    cls: type[Service],
    robot: RobotSpec,
    name: str | None,
    params: dict[str, Any] | None,
    steps: int,
    seed: int,
    inputs: Inputs | None,
    timeout: float,
    run: dict[str, Any],
) -> CheckReport:
    try:
        service = build_service(cls, robot, name, params, seed=seed, sim=True, run=run)
    except Exception as exc:  # noqa: BLE001 - reported as the check that failed
        raise ServiceCheckError("build", name or cls.__name__, f"{type(exc).__name__}: {exc}") from exc
    sname = service.name
    keys = service.keys

    def fail(check: str, message: str) -> ServiceCheckError:
        return ServiceCheckError(check, sname, message)

    hub = MemoryHub(robot.runtime.robot_id, robot.vocabulary)
    bus = hub.bus(sname)
    phase, stepped = tick_phase(service), is_stepped(service)
    report = CheckReport(sname, phase, stepped, declared_publications(service), stats=bus.stats)
    current = asyncio.current_task()
    before = asyncio.all_tasks()
    started = False
    failure: ServiceCheckError | None = None
    try:
        try:
            await asyncio.wait_for(service.start(bus), timeout)
            started = True
            await hub.settle(timeout)
        except TimeoutError:
            raise fail("start", f"start() did not return within {timeout}s") from None
        except AssertionError as exc:
            raise fail("start", f"handlers busy after start(): {exc}") from None
        except Exception as exc:  # noqa: BLE001 - reported as the check that failed
            raise fail("start", f"start() raised {exc!r}") from exc
        if keys.alive(sname) not in hub.tokens:
            raise fail("start", f"no liveliness token {keys.alive(sname)} after start() (tokens: {sorted(hub.tokens)})")
        _declared_use(service, bus, hub, fail)
        await _steps(service, hub, report, robot, steps, inputs, timeout, fail)
    except ServiceCheckError as exc:
        failure = exc
    if started:  # stopped even after a failed check; the first failure is the one reported
        try:
            await asyncio.wait_for(service.stop(), timeout)
            if keys.alive(sname) in hub.tokens:
                raise fail("stop", f"liveliness token {keys.alive(sname)} still held after stop()")
        except TimeoutError:
            failure = failure or fail("stop", f"stop() did not return within {timeout}s")
        except ServiceCheckError as exc:
            failure = failure or exc
        except Exception as exc:  # noqa: BLE001
            failure = failure or fail("stop", f"stop() raised {exc!r}")
    else:
        await bus.close()
    for _ in range(3):  # tasks that were cancelled finish in the next turns
        await asyncio.sleep(0)
    left = [t for t in asyncio.all_tasks() - before if t is not current and not t.done()]
    if left:
        names = sorted(t.get_name() for t in left)
        for t in left:
            t.cancel()
        await asyncio.gather(*left, return_exceptions=True)
        failure = failure or fail("stop", f"task(s) still running after stop(): {names}")
    if failure is not None:
        raise failure
    if service.lost:  # on_stop raised WorkLost
        raise fail("stop", f"stopped with an error: {service.lost}")
    return report


def _foreign_framework_key(service: Service, key: str) -> str | None:
    """What is wrong with ``key`` (a key or key expression) as one ``service`` publishes
    on: a tick, or another's key of the clock, health or topics families; else ``None``."""
    keys, name = service.keys, service.name
    expr = zenoh.KeyExpr(key)
    if expr.intersects(zenoh.KeyExpr(keys.clock_tick())):
        return "the clock's ticks"
    for family in (keys.clock_ack, keys.health, keys.topics):
        own = family(name)
        if key != own and expr.intersects(zenoh.KeyExpr(family(WILD))):
            return f"a key of another service than its own {own}"
    return None


def _declared_use(service: Service, bus: Any, hub: MemoryHub, fail: Callable[[str, str], ServiceCheckError]) -> None:
    """What the started service subscribes to, answers and holds is what ``topics()`` says:
    the router's access control is derived from it, so anything else is refused there; it
    declares no publication on the framework's keys but its own (the ACL would allow it)."""
    topics = service.topics()
    for key in topics.publishes:
        wrong = _foreign_framework_key(service, str(key))
        if wrong is not None:
            raise fail("declared", f"topics().publishes has {key}: {wrong}")
    used = {
        "subscribes": sorted({sub.key for sub in bus._subs if sub.kind == "message"}),
        "queryables": sorted({sub.key for sub in bus._subs if sub.kind == "query"}),
        "tokens": sorted(hub.tokens),
    }
    for what, keys in used.items():
        declared = getattr(topics, what, None)
        if declared is None:
            continue
        exprs = [zenoh.KeyExpr(d) for d in declared]
        for key in keys:
            if not any(e.includes(zenoh.KeyExpr(key)) for e in exprs):
                raise fail(
                    "declared",
                    f"after start(): {what} {key}, which topics().{what} does not include ({[str(e) for e in exprs]})",
                )


async def _steps(
    service: Service,
    hub: MemoryHub,
    report: CheckReport,
    robot: RobotSpec,
    steps: int,
    inputs: Inputs | None,
    timeout: float,
    fail: Callable[[str, str], ServiceCheckError],
) -> None:
    """Tick ``steps`` steps, feed the inputs, check what the service published in each."""
    exprs = [zenoh.KeyExpr(d) for d in report.declared]
    models = {p.key: p.model for p in service.publications()}  # Pub(key, Model): a class or a union
    ack_key = service.keys.clock_ack(report.name)
    step_ends = [zenoh.KeyExpr(str(sub.key)) for sub in service.subscriptions() if sub.qos.ends_step]
    lag = _LoopLag(asyncio.get_running_loop())
    try:
        for step in range(steps):
            await _step(
                service, hub, report, step, inputs, timeout, fail, exprs, models, ack_key, step_ends, robot.dt, lag
            )
    finally:
        lag.close()


class _LoopLag:
    """How late the event loop ran a callback due every ``interval`` seconds: how long
    something held the loop (a handler or tick that blocks it). A callback, not a task."""

    def __init__(self, loop: asyncio.AbstractEventLoop, interval: float = 0.02) -> None:
        self.loop, self.interval, self.worst = loop, interval, 0.0
        self._due = loop.time() + interval
        self._handle = loop.call_at(self._due, self._beat)

    def _beat(self) -> None:
        now = self.loop.time()
        self.worst = max(self.worst, now - self._due)
        self._due = now + self.interval
        self._handle = self.loop.call_at(self._due, self._beat)

    def take(self) -> float:
        """The longest hold since the last take (the one still going included)."""
        worst, self.worst = max(self.worst, self.loop.time() - self._due), 0.0
        return worst

    def close(self) -> None:
        self._handle.cancel()


async def _step(
    service: Service,
    hub: MemoryHub,
    report: CheckReport,
    step: int,
    inputs: Inputs | None,
    timeout: float,
    fail: Callable[[str, str], ServiceCheckError],
    exprs: list[zenoh.KeyExpr],
    models: dict[str, Any],
    ack_key: str,
    step_ends: list[zenoh.KeyExpr],
    dt: float,
    lag: _LoopLag,
) -> None:
    """One step: its tick and inputs, then the checks of what the service published in it."""
    keys, sname, phase = service.keys, report.name, report.phase
    context = hub.vocabulary.context()
    stats = hub.buses[0].stats if hub.buses else None
    mark = len(hub.published)
    errors = stats.errors if stats is not None else 0
    tick = None
    feed: list[Row] = []
    given = _step_inputs(inputs, step, None)
    if phase is not None:
        tick = Tick(step=step, phase=phase, t=step * dt, dt=dt, mode="sim")
        given = _step_inputs(inputs, step, tick)
        tick_key = keys.clock_tick(phase)
        at = next((i for i, (key, _) in enumerate(given) if key == tick_key), None)
        if at is None:  # after the tick
            feed = [(tick_key, tick), *given]
        else:  # where the inputs place it
            feed = [*given[:at], (tick_key, tick), *(row for row in given[at + 1 :] if row[0] != tick_key)]
    else:
        feed = given
    for key, msg in feed:
        if msg is None:
            raise TypeError(f"check_service inputs: step {step}: a row on {key} without a message")
    lag.take()
    try:
        for key, msg in feed:
            hub.publish(key, msg)
        await hub.settle(timeout)
    except AssertionError as exc:
        settled: AssertionError | None = exc
    else:
        settled = None
    held = lag.take()
    if held > timeout:  # settle cannot time out while the loop is held: it is seen after
        raise fail(
            "blocking",
            f"step {step}: a handler or on_tick held the event loop for {held:.1f}s, over the "
            f"timeout of {timeout}s (every other service waits: await, or run it in a thread)",
        )
    if settled is not None:
        raise fail("settle", f"step {step}: {settled}") from None
    out = [p for p in hub.published[mark:] if p.source == sname]
    report.steps.append(out)
    if stats is not None and stats.errors > errors:
        raise fail(
            "errors",
            f"step {step}: {stats.errors - errors} handler or tick failure(s) "
            "(the log has handler_failed / tick_failed with the traceback)",
        )
    for p in out:
        kx = zenoh.KeyExpr(p.key)
        wrong = _foreign_framework_key(service, p.key)
        if wrong is not None:
            raise fail("declared", f"step {step}: published on {p.key}: {wrong}")
        if isinstance(p.msg, TickAck) and p.msg.service != sname:
            raise fail("acks", f"step {step}: published on {p.key} a TickAck of {p.msg.service!r}, not its own")
        if not any(e.includes(kx) for e in exprs):
            raise fail(
                "declared",
                f"step {step}: published on {p.key}, which it does not declare (declared: {list(report.declared)})",
            )
        if p.error is not None:
            raise fail("valid", f"step {step}: {p.key}: {p.error}")
        model = models.get(p.key) or next((m for k, m in models.items() if zenoh.KeyExpr(k).includes(kx)), None)
        if model is not None and not isinstance(p.msg, model):
            try:
                TypeAdapter(model).validate_json(p.payload, context=context)
            except Exception as exc:  # noqa: BLE001
                what = getattr(model, "__name__", None) or str(model)
                raise fail("valid", f"step {step}: {p.key}: not a {what}: {exc}") from None
    acks = [p.msg for p in out if p.key == ack_key]
    if report.stepped:
        # the base acknowledges again each repeat of a step's QoS.STEP message (the
        # arbiter re-sends its decision when the clock re-sends a tick): a step may have
        # as many as the times its message came on one such key, one if none came
        came = _step_messages(hub.published[mark:], step_ends)
        steps_acked = [getattr(a, "step", None) for a in acks]
        allowed = {s: n for s, n in came.items() if s != step}
        allowed[step] = max(1, came.get(step, 0))
        own = [s for s in steps_acked if s == step]
        if not own or any(s not in allowed or steps_acked.count(s) > allowed[s] for s in steps_acked):
            seen = [(getattr(a, "service", None), getattr(a, "step", None)) for a in acks]
            raise fail(
                "acks",
                f"step {step}: a stepped service acknowledges each tick exactly once (again only "
                f"for a repeated QoS.STEP message: {allowed}); "
                f"saw {len(acks)} acknowledgement(s) (service, step): {seen}",
            )
    elif acks:
        raise fail("acks", f"step {step}: a service that is not stepped acknowledged {len(acks)} time(s)")


def _step_messages(published: list[Published], step_ends: list[zenoh.KeyExpr]) -> dict[int, int]:
    """Step -> the most times a message of that step came on one ``QoS.STEP`` key."""
    counts: dict[tuple[str, int], int] = {}
    for p in published:
        step = getattr(p.msg, "step", None)
        if not isinstance(step, int) or getattr(p.msg, "preview", False) or p.error is not None:
            continue
        if any(e.includes(zenoh.KeyExpr(p.key)) for e in step_ends):
            counts[p.key, step] = counts.get((p.key, step), 0) + 1
    out: dict[int, int] = {}
    for (_, step), n in counts.items():
        out[step] = max(out.get(step, 0), n)
    return out


def _same(first: CheckReport, second: CheckReport) -> None:
    """Both runs published the same messages in the same order, step by step."""
    for step, (a, b) in enumerate(zip(first.steps, second.steps)):
        rows_a = [(p.key, p.payload) for p in a]
        rows_b = [(p.key, p.payload) for p in b]
        if rows_a == rows_b:
            continue
        for i, (pa, pb) in enumerate(zip(a, b)):
            if (pa.key, pa.payload) != (pb.key, pb.payload):
                raise ServiceCheckError(
                    "determinism",
                    first.name,
                    f"step {step}, publication {i}: same seed and inputs, different "
                    f"outputs:\n  run 1: {_show(pa)}\n  run 2: {_show(pb)}",
                )
        raise ServiceCheckError(
            "determinism", first.name, f"step {step}: same seed and inputs, {len(a)} then {len(b)} publications"
        )


def recorded_inputs(
    path: str | Path,
    cls: type[Service],
    spec: RobotSpec | str | Path | dict[str, Any] | None = None,
    *,
    name: str | None = None,
    params: dict[str, Any] | None = None,
) -> list[list[tuple[str, Message]]]:
    """What a service built as :func:`check_service` builds it would have heard in the
    recording at ``path`` (a :mod:`minibus.record` MCAP file), by step: every message on a
    key it subscribes to, validated by that subscription's model, in recorded order, with
    its own tick where it was recorded; a message before the first tick goes to step 0."""
    from minibus.record.recording import Recording

    robot = load_spec(spec)
    service = build_service(cls, robot, name, params)
    subs = [(zenoh.KeyExpr(str(sub.key)), sub.model) for sub in service.subscriptions()]
    phase = tick_phase(service)
    tick_key = service.keys.clock_tick(phase) if phase is not None else None
    ticks = zenoh.KeyExpr(service.keys.clock_tick("*"))
    context = robot.vocabulary.context()
    steps: list[list[tuple[str, Message]]] = [[]]
    for rec in Recording(path).messages():
        kx = zenoh.KeyExpr(rec.key)
        if ticks.includes(kx):
            tick = Tick.model_validate_json(rec.data)
            while len(steps) <= tick.step:
                steps.append([])
            if rec.key == tick_key:
                steps[tick.step].append((rec.key, tick))
            continue
        model = next((m for expr, m in subs if expr.includes(kx)), None)
        if model is not None:
            steps[len(steps) - 1].append((rec.key, model.model_validate_json(rec.data, context=context)))
    return steps
