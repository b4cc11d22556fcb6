"""An in-memory bus for unit tests of a service: no Zenoh router, no session, no thread.

Inputs: ``async with MemoryHub(robot_id, vocabulary) as hub``; ``await hub.start(service)``
runs it on a new :class:`MemoryBus` (or ``await service.start(hub.bus(name))``). The test
feeds it with ``hub.tick(step, phase)``, ``hub.publish(key, msg)`` or ``hub.publish_raw``,
and waits with ``await hub.settle()`` until every handler has run.
Outputs: ``hub.published`` (every publication of a bus, as :class:`Published`, in order;
``bus.published`` those of one bus), with ``bus.stats`` counting as on the real bus.
Delivery is :class:`~minibus.bus.local.LocalHub`'s and each bus's mailbox: every message
goes through its JSON and the subscriber's model with the vocabulary, then the bus's
trust guard; invalid ones are rejects; handlers run one at a time, in arrival order, on
the running loop, with the subscription's policy. Liveliness tokens, queryables
(``await bus.query``) and ``bus.alive`` work between the buses of one hub.
Failures: :meth:`MemoryHub.settle` raises ``AssertionError`` when handlers are still busy
after its timeout; a message invalid against its own model is kept with its ``error``.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, TypeVar, cast

import zenoh
from pydantic import ValidationError

from minibus.bus.bus import Bus
from minibus.bus.keys import Keys
from minibus.bus.local import LocalHub
from minibus.bus.mailbox import Policy, Subscription
from minibus.bus.schemas import Message, Tick, Vocabulary
from minibus.errors import format_validation_error

M = TypeVar("M", bound=Message)

__all__ = ["MemoryBus", "MemoryHub", "Published"]


@dataclass(frozen=True)
class Published:
    """One publication seen by a :class:`MemoryHub`: who, where, what (as it would arrive)."""

    source: str  #: the publishing bus's name (``"test"`` for :meth:`MemoryHub.publish`)
    key: str
    msg: Message  #: the message after its JSON round trip (the original if that failed)
    payload: bytes  #: its JSON
    error: str | None = None  #: why it does not validate against its own model, else None


class _Entity:
    """What a null session declares: undeclaring runs ``on_undeclare`` once."""

    def __init__(self, on_undeclare: Callable[[], None] | None = None) -> None:
        self._on_undeclare = on_undeclare

    def undeclare(self) -> None:
        if self._on_undeclare is not None:
            hook, self._on_undeclare = self._on_undeclare, None
            hook()


class _NoMatch:
    matching = False


class _Watch(_Entity):
    """The hub's ``mini/**`` watch on a null session: no remote subscriber, ever."""

    matching_status = _NoMatch()

    def declare_matching_listener(self, *args: Any, **kw: Any) -> _Entity:
        return _Entity()


class _NullSession:
    """The session of a memory hub and its buses: declares nothing anywhere (the hub delivers)."""

    def __init__(self) -> None:
        self._closed = False

    def declare_subscriber(self, *args: Any, **kw: Any) -> _Entity:
        return _Entity()

    def declare_publisher(self, *args: Any, **kw: Any) -> _Watch:
        return _Watch()

    def is_closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        self._closed = True


class _Query:
    """A query handed to a queryable's mailbox, as Zenoh hands one over."""

    def __init__(self, future: asyncio.Future[list[tuple[str, str]]]) -> None:
        self.future = future
        self.replies: list[tuple[str, str]] = []

    def reply(self, key: str, payload: str) -> None:
        self.replies.append((key, payload))

    def drop(self) -> None:
        if not self.future.done():
            self.future.set_result(self.replies)


class MemoryHub(LocalHub):
    """The buses of one in-memory robot, and what they published (see the module docstring)."""

    def __init__(self, robot_id: str = "mini", vocabulary: Vocabulary | None = None) -> None:
        self.robot_id = robot_id
        self.vocabulary = vocabulary or Vocabulary()
        self._context = self.vocabulary.context()
        self.buses: list[MemoryBus] = []
        self.published: list[Published] = []
        self.tokens: dict[str, int] = {}  # key -> how many declarations hold it
        self._liveliness: list[Subscription] = []
        self._queryables: list[tuple[MemoryBus, Subscription]] = []
        self._services: list[Any] = []
        self.keys = Keys(robot_id)
        super().__init__(_NullSession())  # type: ignore[arg-type]  # LocalHub's routing; nothing is remote

    def bus(self, name: str = "service") -> MemoryBus:
        """A new bus of this hub (start it, or let ``service.start`` do it)."""
        bus = MemoryBus(self, name)
        self.buses.append(bus)
        return bus

    async def start(self, service: Any) -> MemoryBus:
        """Start ``service`` on a new bus named after it; :meth:`aclose` stops it."""
        bus = self.bus(service.name)
        await service.start(bus)
        self._services.append(service)
        return bus

    def tick(self, step: int, phase: int, dt: float = 1.0, mode: Literal["sim", "realtime"] = "sim") -> Tick:
        """Publish the clock's tick of ``phase`` of ``step`` (``t = step * dt``); return it."""
        tick = Tick(step=step, phase=int(phase), t=step * dt, dt=dt, mode=mode)
        self.publish(self.keys.clock_tick(int(phase)), tick)
        return tick

    async def aclose(self) -> None:
        """Stop the services :meth:`start` started (last first), then close every bus."""
        try:
            while self._services:
                await self._services.pop().stop()
        finally:  # a service whose stop failed still leaves no bus open
            for bus in self.buses:
                await bus.close()

    async def __aenter__(self) -> MemoryHub:
        return self

    async def __aexit__(self, *exc: Any) -> None:
        await self.aclose()

    # -- what the test does -----------------------------------------------------------
    def publish(self, key: str, msg: Message) -> None:  # type: ignore[override]
        """Deliver ``msg`` to every subscriber of ``key`` as a message from outside arrives."""
        self._emit(None, key, msg)

    def publish_raw(self, key: str, payload: bytes | str) -> None:  # type: ignore[override]
        """Bytes as they are, validated by each subscriber's bus (a reject if invalid); raw
        publications are delivered only, not kept in :attr:`published`."""
        self._emit_raw(None, key, payload)

    def _emit(self, bus: MemoryBus | None, key: str, msg: Message) -> None:
        payload = type(msg).__pydantic_serializer__.to_json(msg)
        if bus is not None:
            bus.stats.msgs_out += 1
            bus._publishers.setdefault(key, None)  # published here (minibus graph)
        try:
            received, error = type(msg).model_validate_json(payload, context=self._context), None
        except ValidationError as exc:  # kept: the test or the checker says what failed
            received, error = msg, f"not a valid {type(msg).__name__}: {format_validation_error(exc, first=True)}"
        except Exception as exc:  # noqa: BLE001
            received, error = msg, f"not a valid {type(msg).__name__}: {exc}"
        self.published.append(Published(bus.name if bus is not None else "test", key, received, payload, error))
        self._deliver(self.route(key), key, payload)

    def _emit_raw(self, bus: MemoryBus | None, key: str, payload: bytes | str) -> None:
        data = payload.encode() if isinstance(payload, str) else bytes(payload)
        if bus is not None:
            bus.stats.msgs_out += 1
        for sub in self.route(key):
            mailbox = sub.bus._mailbox
            if mailbox is not None:
                mailbox.post(sub, data, key)

    def of(self, key: str, model: type[M] | None = None) -> list[M]:
        """The messages published on keys that ``key`` (a key expression) includes."""
        expr = zenoh.KeyExpr(key)
        return [
            cast(M, p.msg)
            for p in self.published
            if expr.includes(zenoh.KeyExpr(p.key)) and (model is None or isinstance(p.msg, model))
        ]

    def quiet(self) -> bool:
        """Nothing is waiting for a handler and no handler is running."""
        if self._inbox or self._scheduled:
            return False
        for bus in self.buses:
            box = bus._mailbox
            if box is not None and (box._inbox or box._queue or box._scheduled or not box._idle):
                return False
        return True

    async def settle(self, timeout: float = 5.0) -> None:
        """Return once every message published so far (and what its handlers published,
        and so on) has been handled; ``AssertionError`` after ``timeout`` seconds."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        spins = 0
        while True:
            await asyncio.sleep(0)
            if self.quiet():
                await asyncio.sleep(0)  # a callback scheduled by the last handler runs first
                if self.quiet():
                    return
            spins += 1
            if spins > 100:  # a handler awaits something else (a thread, a timer): do not spin
                await asyncio.sleep(0.001)
            if loop.time() > deadline:
                busy = [b.name for b in self.buses if b._mailbox is not None and not b._mailbox._idle]
                raise AssertionError(
                    f"handlers still busy after {timeout}s (buses: {busy}, waiting: {len(self._inbox)})"
                )

    # -- liveliness and queries (for the buses) ------------------------------------------
    def _token(self, key: str, alive: bool) -> None:
        before = self.tokens.get(key, 0)
        now = before + (1 if alive else -1)
        if now > 0:
            self.tokens[key] = now
        else:
            self.tokens.pop(key, None)
        if (before == 0) == alive:  # appeared or vanished
            expr = zenoh.KeyExpr(key)
            for sub in list(self._liveliness):
                box = sub.bus._mailbox
                if box is not None and zenoh.KeyExpr(sub.key).intersects(expr):
                    box.post(sub, alive, key)

    def alive_keys(self, key: str) -> list[str]:
        expr = zenoh.KeyExpr(key)
        return sorted(k for k in self.tokens if expr.intersects(zenoh.KeyExpr(k)))

    async def ask(self, key: str, model: type[M], timeout: float) -> list[tuple[str, M]]:
        loop = asyncio.get_running_loop()
        expr = zenoh.KeyExpr(key)
        asked = []
        for bus, sub in list(self._queryables):
            box = bus._mailbox
            if box is not None and zenoh.KeyExpr(sub.key).intersects(expr):
                query = _Query(loop.create_future())
                box.post(sub, query, sub.key)
                asked.append(query)
        out: list[tuple[str, M]] = []
        for query in asked:
            try:
                replies = await asyncio.wait_for(query.future, timeout)
            except TimeoutError:
                continue
            for rkey, payload in replies:
                try:
                    out.append((rkey, model.model_validate_json(payload, context=self._context)))
                except Exception:  # noqa: BLE001 - as on the bus: an invalid reply is left out
                    pass
        return out


class MemoryBus(Bus):
    """A :class:`~minibus.bus.Bus` whose deliveries go through its :class:`MemoryHub` only."""

    def __init__(self, hub: MemoryHub, name: str = "service") -> None:
        super().__init__(_NullSession(), hub.robot_id, hub.vocabulary)  # type: ignore[arg-type]
        self.hub: MemoryHub = hub
        self.name = name
        self.publish_thread = False

    def publish(self, key: str, msg: Message) -> None:
        """As :meth:`Bus.publish`: recorded by the hub, delivered to every matching subscriber."""
        self.hub._emit(self, key, msg)

    def publish_raw(self, key: str, payload: bytes | str) -> None:
        self.hub._emit_raw(self, key, payload)

    @property
    def published(self) -> list[Published]:
        """This bus's publications, in order."""
        return [p for p in self.hub.published if p.source == self.name]

    def subscribe(
        self,
        key: str,
        model: type[M],
        handler: Callable[[M], Any],
        *,
        policy: Policy | str = Policy.FIFO,
        maxsize: int | None = None,
        with_key: bool = False,
        stream: bool = False,
    ) -> Subscription:
        """As :meth:`Bus.subscribe`; ``stream`` is ordered like the others here."""
        return super().subscribe(key, model, handler, policy=policy, maxsize=maxsize, with_key=with_key)

    def subscribe_liveliness(
        self, key: str, handler: Callable[[str, bool], Any], *, history: bool = True
    ) -> Subscription:
        mailbox = self._require_started()
        sub = Subscription(self, key, None, handler, Policy.FIFO, self.default_maxsize, "liveliness")
        hub = self.hub
        hub._liveliness.append(sub)
        sub.zenoh_sub = _Entity(lambda: hub._liveliness.remove(sub))
        self._subs.add(sub)
        if history:
            for token in hub.alive_keys(key):
                mailbox.post(sub, True, token)
        return sub

    def declare_token(self, key: str) -> Any:
        hub = self.hub
        hub._token(key, True)
        token = _Entity(lambda: hub._token(key, False))
        self._declared.append(token)
        return token

    def declare_queryable(self, key: str, reply: Callable[[], Message | None]) -> None:
        self._require_started()
        sub = Subscription(self, key, None, reply, Policy.FIFO, self.default_maxsize, "query")
        entry = (self, sub)
        self.hub._queryables.append(entry)
        self._declared.append(_Entity(lambda: self.hub._queryables.remove(entry)))
        self._subs.add(sub)

    async def query(self, key: str, model: type[M], timeout: float = 1.0) -> list[tuple[str, M]]:
        return await self.hub.ask(key, model, timeout)

    async def alive(self, key: str, timeout: float = 1.0) -> list[str]:
        return self.hub.alive_keys(key)

    async def close(self) -> None:
        await super().close()
        self.session.close()
