"""Messages that arrive while a service's ``on_start`` runs: held, then handled in order.

:class:`_StartGate` declares a service's subscriptions before ``on_start`` with stand-in
handlers that queue (bounded per subscription by its policy; what is dropped is counted),
then runs what was held in arrival order and hands the real handlers to the bus.
"""

from __future__ import annotations

import asyncio
import inspect
from collections import deque
from collections.abc import Callable
from typing import Any

from minibus.bus import Bus, Policy
from minibus.bus.schemas import Message


class _StartGate:
    """Holds the messages a service receives while its ``on_start`` runs, then hands them
    to their handlers in arrival order, before any later message.

    The subscriptions are declared before ``on_start`` (nothing published meanwhile is
    lost, a tick included: its acknowledgement only comes later, and the lock-step clock
    waits for it), but each is declared with a stand-in handler that only queues. Queues
    are bounded like the bus's own: per subscription, ``latest`` keeps the newest message
    and ``fifo`` keeps ``maxsize`` and drops newer ones (counted in ``dropped``).
    :meth:`open` runs the held messages, then puts the real handlers in place: from then
    on the bus calls them directly, at no cost per message."""

    def __init__(self, bus: Bus, log) -> None:
        self.bus, self.log = bus, log
        self.held: deque[list] = deque()  # [slot, args]; a superseded entry's slot is None
        self.slots: list[_Slot] = []

    def subscribe(
        self,
        key: str,
        model: type[Message],
        handler: Callable[..., Any],
        *,
        policy: Policy,
        maxsize: int | None = None,
        with_key: bool = False,
    ) -> None:
        slot = _Slot(key, handler)
        if inspect.iscoroutinefunction(handler):  # the same kind of callable: the bus treats it alike

            async def held(*args: Any) -> None:
                if slot.open:  # a bus that kept this stand-in after open()
                    return await handler(*args)
                self.hold(slot, args)
        else:

            def held(*args: Any) -> Any:
                if slot.open:
                    return handler(*args)
                self.hold(slot, args)

        slot.sub = self.bus.subscribe(key, model, held, policy=policy, maxsize=maxsize, with_key=with_key)
        self.slots.append(slot)

    def hold(self, slot: _Slot, args: tuple) -> None:
        sub = slot.sub
        if sub.policy is Policy.LATEST and slot.last is not None:
            slot.last[0] = None  # superseded: only the newest waits
            slot.count -= 1
            self.bus.stats.dropped += 1
        elif sub.policy is Policy.FIFO and slot.count >= sub.maxsize:
            self.bus.stats.dropped += 1
            if not slot.overflowed:
                slot.overflowed = True
                self.log.warning("queue_overflow", key=slot.key, maxsize=sub.maxsize, during="on_start")
            return
        entry = slot.last = [slot, args]
        slot.count += 1
        self.held.append(entry)

    async def open(self) -> None:
        """Run every held message (and those arriving meanwhile), then hand over."""
        held = self.held
        while held:
            slot, args = held.popleft()
            if slot is None:
                continue
            slot.count -= 1
            if slot.last is not None and slot.last[1] is args:
                slot.last = None
            try:
                result = slot.handler(*args)
                if result is not None and inspect.isawaitable(result):
                    await result
            except asyncio.CancelledError:
                raise
            except Exception:  # noqa: BLE001 - as on the bus: a failing handler must not kill the service
                self.bus.handler_failed(slot.key, slot.sub.key)
        for slot in self.slots:  # nothing is held and nothing runs: the bus calls the handlers now
            slot.open = True
            slot.sub.handler = slot.handler
            slot.sub.is_async = inspect.iscoroutinefunction(slot.handler)


class _Slot:
    """One gated subscription: its real handler and what it holds."""

    __slots__ = ("key", "handler", "sub", "last", "count", "overflowed", "open")

    def __init__(self, key: str, handler: Callable[..., Any]) -> None:
        self.key, self.handler = key, handler
        self.sub: Any = None
        self.last: list | None = None
        self.count = 0
        self.overflowed = False
        self.open = False
