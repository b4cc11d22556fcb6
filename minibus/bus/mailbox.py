"""The one hand-over from Zenoh's threads into the asyncio loop.

Zenoh runs subscriber callbacks inline on its receiving threads (:func:`_inline`, so
samples keep their order across subscriptions). :meth:`Mailbox.post` is the only way in:
it takes a sample, bounds what waits (per subscription by its :class:`Policy`, ``latest``
keeping the newest, ``fifo`` up to ``maxsize``; in all by :attr:`Mailbox.INBOX_BYTES`) and
wakes the loop with ``call_soon_threadsafe``. On the loop the drain validates each sample
(:meth:`~minibus.bus.bus.Bus.decode`) and hands it to its handler, one at a time, in
arrival order. What is dropped or rejected is counted in :class:`BusStats`, never raised.
"""

from __future__ import annotations

import asyncio
import collections
import enum
import inspect
import threading
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import zenoh

from minibus.bus import threadstate
from minibus.bus.schemas import Message, Vocabulary

if TYPE_CHECKING:
    from minibus.bus.bus import Bus
    from minibus.log import Logger


# -- the thread -> asyncio hand-over ----------------------------------------------------


def _inline(callback: Callable[[Any], None]) -> zenoh.handlers.Callback[Any]:
    """Run ``callback`` on the Zenoh thread that received the sample.

    zenoh-python's default runs each subscriber's Python callback on a thread of its own,
    which loses the order of samples across subscriptions (measured: ~25 % of
    consecutive samples on six keys arrived out of order). :meth:`Mailbox.post` is quick
    and never blocks, so it can run inline, and arrival order is kept end to end. The
    Zenoh thread keeps its Python thread state from its first callback on
    (:mod:`minibus.bus.threadstate`): else one is made and destroyed for every sample, which
    cost an ordered subscription three quarters of its throughput.
    """
    return zenoh.handlers.Callback(threadstate.kept(callback), indirect=False)


class Policy(str, enum.Enum):
    """Overflow policy of a subscription's queue."""

    LATEST = "latest"  #: keep only the newest pending sample (sensor streams)
    FIFO = "fifo"  #: keep every sample up to maxsize, drop newer ones beyond (commands)


@dataclass
class BusStats:
    """Counters of one bus (one service)."""

    msgs_in: int = 0
    msgs_out: int = 0
    rejected: int = 0
    dropped: int = 0
    errors: int = 0


#: a subscription's handler: a message's (sync or async, what it returns is awaited if
#: awaitable), a liveliness subscription's or a queryable's reply (a message or ``None``)
Handler = Callable[..., Any]


class _Oversize(int):
    """The size of a payload over the bus's cap, posted instead of its bytes."""

    def __len__(self) -> int:
        return int(self)


class Subscription:
    """One typed subscription: its key, model, handler and bounded queue."""

    def __init__(
        self,
        bus: Bus,
        key: str,
        model: type[Message] | None,
        handler: Handler,
        policy: Policy,
        maxsize: int,
        kind: Literal["message", "liveliness", "query"] = "message",
        with_key: bool = False,
    ) -> None:
        self.bus, self.key, self.model, self.handler = bus, key, model, handler
        self.policy, self.maxsize, self.kind, self.with_key = Policy(policy), maxsize, kind, with_key
        self.is_async = inspect.iscoroutinefunction(handler)
        #: a message for a sync handler: the drain may validate it and hand it over itself
        self.fast = kind == "message" and not self.is_async
        self.pending = 0
        self.overflows = 0
        self.last_entry: list[Any] | None = None  # its queue entry, [sub, item, key]
        self.zenoh_sub: Any = None
        # samples of this subscription posted by Zenoh's threads / taken by the loop's drain
        # (each side writes one of them; a lost update of two threads at once loosens the
        # bound by one for good, never tightens it): at most ``inbox_max`` wait, so a flood
        # on one key cannot crowd another's samples (a tick, a command) out of the inbox
        self.inboxed = 0
        self.drained = 0
        self.inbox_max = max(maxsize, Mailbox.DRAIN_BATCH)  # its policy's own bound, at least a drain's worth
        #: a stream subscription's reader thread and hand-over (:mod:`minibus.bus.stream`)
        self.reader: Any = None
        self.handover: Any = None

    def close(self) -> None:
        if self.handover is not None:
            self.handover.close()  # nothing more reaches the mailbox
            if self.bus._mailbox is not None:
                self.bus._mailbox.streams.discard(self)
        if self.reader is not None:
            self.reader.close()  # undeclares; the thread drains and ends (bounded join)
            self.reader = None
        if self.zenoh_sub is not None:
            self.zenoh_sub.undeclare()
            self.zenoh_sub = None
        self.bus._subs.discard(self)
        if self.bus.hub is not None:
            self.bus.hub.remove(self)


#: per vocabulary (by identity), validated messages by (model, payload), shared by the
#: buses of a process that use that vocabulary
_DECODED: dict[int, tuple[Vocabulary, dict[tuple[type[Message], bytes], Message]]] = {}
_DECODED_MAX = 2048


def _decoded_for(vocabulary: Vocabulary) -> dict[tuple[type[Message], bytes], Message]:
    entry = _DECODED.get(id(vocabulary))
    if entry is None or entry[0] is not vocabulary:  # new, or an id reused by another object
        if len(_DECODED) >= 64:  # bounded: a process rarely has more than one vocabulary
            _DECODED.clear()
        entry = _DECODED[id(vocabulary)] = (vocabulary, {})
    return entry[1]


_AWAIT: Any = object()  # a queue entry whose item is an awaitable the consumer must await in turn


class Mailbox:
    """The one place where Zenoh threads hand work to the asyncio loop.

    Entries keep their arrival order across subscriptions; a ``latest`` subscription
    replaces its pending entry (the old one is skipped, counted as dropped). A message is
    validated as it is accepted (``decode``), before it takes a place in the queue: a
    flood of garbage is rejected and counted, and never pushes a valid message out.
    """

    DRAIN_BATCH = 1024  #: samples accepted per turn of the loop at most
    #: samples (and payload bytes) Zenoh's threads may leave for the loop at most; beyond,
    #: a new sample is dropped on Zenoh's thread and counted (a flood faster than the loop
    #: validates must not grow the process: the policies apply only once it is accepted)
    INBOX_MAX = 65_536
    INBOX_BYTES = 8 << 20  #: counting ENTRY_COST for each entry beside its payload
    ENTRY_COST = 200  #: bytes an entry takes beside its payload (the tuple, the bytes object's header)

    def __init__(
        self,
        loop: asyncio.AbstractEventLoop,
        stats: BusStats,
        log: Logger,
        decode: Callable[[str, Any, type[Message]], Message | None] | None = None,
        direct: Callable[[Subscription, Any, str], Awaitable[None] | None] | None = None,
        check: Callable[[str, Any], Any] | None = None,
    ) -> None:
        self._loop, self._stats, self._log = loop, stats, log
        self._decode = decode
        self._check = check  # a message validated by its local publisher (minibus.bus.local): guard only
        # hands an accepted entry of a sync handler to it at once when the consumer is idle
        # (nothing queued, nothing running): one loop iteration less per message, same order
        self._direct = direct
        self._idle = False
        self._thread = threading.get_ident()  # the loop's thread (the mailbox is made in the loop)
        self._queue: collections.deque[list[Any]] = collections.deque()  # [sub or _AWAIT or None, item, key]
        self._wake = asyncio.Event()
        self._closed = False
        # posted by Zenoh threads, not yet accepted by the loop; one call_soon_threadsafe
        # drains every sample posted while it was pending (deque appends/pops are atomic)
        self._inbox: collections.deque[tuple[Subscription | None, Any, str, bool]] = collections.deque()
        self._scheduled = False
        # payload bytes posted to / taken from the inbox (the loop writes only the second). A
        # `+=` from two threads at once may lose an update: that only loosens the bound a little
        self._posted_bytes = 0
        self._taken_bytes = 0
        self.overrun = 0  #: samples dropped because the inbox was full (written by Zenoh's threads)
        self.overrun_key = ""  #: the key of the last of them
        self.overrun_why = ""  #: and why: its subscription's bound ("key"), the inbox's, or a query
        self._overrun_seen = 0  # of which the loop has counted and logged
        self.streams: set[Subscription] = set()  # stream subscriptions (their hand-overs count as pending)

    def post(self, sub: Subscription | None, item: Any, key: str, local: bool = False) -> None:
        """Called on a Zenoh thread; never blocks, never raises. ``local``: ``item`` is a
        message already validated by a publisher of this process (:mod:`minibus.bus.local`)."""
        if sub is not None:
            if sub.kind == "query" and (sub.inboxed - sub.drained >= sub.inbox_max or self.full()):
                self.overrun += 1  # a flood of queries: answered at once with nothing, not queued
                self.overrun_key, self.overrun_why = key, "query"
                item.drop()
                return
            sub.inboxed += 1  # every entry of a subscription, as the drain counts them
            self._posted_bytes += self.ENTRY_COST + (len(item) if type(item) is bytes else 0)
        self._inbox.append((sub, item, key, local))
        if self._scheduled:  # a drain is pending: it will take this entry too
            return
        self._schedule()

    def _schedule(self) -> None:
        """Make sure a drain runs (the inbox got an entry and none was pending)."""
        self._scheduled = True
        try:
            if threading.get_ident() == self._thread:  # a publisher of this process's loop
                self._loop.call_soon(self._drain)  # no self-pipe write, no extra wake-up
            else:
                self._loop.call_soon_threadsafe(self._drain)
        except RuntimeError:  # the loop is closed: the service is stopping
            pass

    def _drain(self) -> None:
        self._scheduled = False  # before popping: a post after this schedules a new drain
        inbox, accept, queue = self._inbox, self._accept, self._queue
        decode, direct = self._decode, self._direct  # both set for a bus's mailbox (not a bare one, in tests)
        # only what was posted before this drain began: under a flood the Zenoh threads
        # refill the inbox faster than it empties, and a drain that ran until it was empty
        # never gave the loop back (seen: `minibus echo` deaf to SIGINT for good)
        taken, cost = 0, self.ENTRY_COST
        for _ in range(min(len(inbox), self.DRAIN_BATCH)):
            sub, item, key, local = inbox.popleft()
            if sub is not None:
                taken += cost + len(item) if type(item) is bytes else cost
                sub.drained += 1
                # the common case, fused (what _accept does for it, without its checks and
                # call): a remote message for a sync handler while the consumer is idle is
                # validated and handed to its handler here, in arrival order
                if (
                    sub.fast
                    and not local
                    and self._idle
                    and not queue
                    and not self._closed
                    and decode is not None
                    and direct is not None
                    and sub.model is not None
                ):
                    msg = decode(key, item, sub.model)
                    if msg is not None:
                        rest = direct(sub, msg, key)
                        if rest is not None:  # the handler returned an awaitable: the consumer awaits it first
                            self._idle = False
                            queue.append([_AWAIT, rest, key])
                            self._wake.set()
                    continue
            accept(sub, item, key, local)
        self._taken_bytes += taken
        if self.overrun != self._overrun_seen:
            self._count_overrun()
        if inbox and not self._scheduled:
            self._scheduled = True
            self._loop.call_soon(self._drain)  # after whatever else is ready (the consumer, signals)

    def full(self) -> bool:
        """Whether the inbox holds its bound of samples or bytes (Zenoh's thread, for a sample)."""
        return len(self._inbox) >= self.INBOX_MAX or self._posted_bytes - self._taken_bytes >= self.INBOX_BYTES

    def _count_overrun(self) -> None:
        """Count (in ``dropped``) and log (1st, 2nd, 4th, ...) the samples dropped at a full inbox."""
        now = self.overrun
        new, self._overrun_seen = now - self._overrun_seen, now
        self._stats.dropped += new
        if now.bit_length() > (now - new).bit_length():
            self._log.warning(
                "inbox_overflow",
                key=self.overrun_key,
                bound=self.overrun_why,
                dropped=now,
                max_samples=self.INBOX_MAX,
                max_bytes=self.INBOX_BYTES,
            )

    def accept_stream(self, sub: Subscription, items: list[tuple[Any, str]], dropped: int) -> None:
        """A batch of a stream subscription (the loop's thread, :class:`minibus.bus.stream.HandOver`):
        each ``(payload, key)`` accepted as if posted; ``dropped`` samples its policy already
        dropped on the reader thread are counted here."""
        if dropped:
            self._stats.dropped += dropped
            if sub.policy is Policy.FIFO:
                before = sub.overflows
                sub.overflows += dropped
                if sub.overflows.bit_length() > before.bit_length():  # past the 1st, 2nd, 4th, ... drop
                    self._log.warning("queue_overflow", key=sub.key, maxsize=sub.maxsize, count=sub.overflows)
        accept = self._accept
        for item, key in items:
            accept(sub, item, key)

    def post_local(self, sub: Subscription, msg: Any, key: str) -> None:
        """Hand over a message validated on publish by this process (the loop's thread)."""
        self.post(sub, msg, key, True)

    def _accept(self, sub: Subscription | None, item: Any, key: str, local: bool = False) -> None:
        if self._closed:
            return
        if self._decode is not None and sub is not None and sub.kind == "message" and sub.model is not None:
            item = self._check(key, item) if local and self._check is not None else self._decode(key, item, sub.model)
            if item is None:  # rejected (counted and logged by decode)
                return
        if self._idle and self._direct is not None and sub is not None and not sub.is_async and not self._queue:
            rest = self._direct(sub, item, key)
            if rest is not None:  # the sync handler returned an awaitable: the consumer awaits it first
                self._idle = False
                self._queue.append([_AWAIT, rest, key])
                self._wake.set()
            return
        entry = [sub, item, key]
        if sub is not None:
            if sub.policy is Policy.LATEST and sub.last_entry is not None and sub.last_entry[0] is not None:
                sub.last_entry[0] = None  # superseded: the consumer skips it
                sub.pending -= 1
                self._stats.dropped += 1
            elif sub.policy is Policy.FIFO and sub.pending >= sub.maxsize:
                self._stats.dropped += 1
                sub.overflows += 1
                if sub.overflows & (sub.overflows - 1) == 0:  # 1st, 2nd, 4th...: a flood cannot drown the log
                    self._log.warning("queue_overflow", key=key, maxsize=sub.maxsize, count=sub.overflows)
                return
            sub.pending += 1
            sub.last_entry = entry
        self._queue.append(entry)
        self._wake.set()

    async def run(self, deliver: Callable[[Subscription, Any, str], Awaitable[None]]) -> None:
        queue = self._queue
        streak = 0
        while True:
            if not queue:
                self._wake.clear()
                self._idle = True
                try:
                    await self._wake.wait()
                finally:
                    self._idle = False
                streak = 0
                continue
            streak += 1
            if streak % self.DRAIN_BATCH == 0:  # sync handlers never yield: give the loop a turn
                await asyncio.sleep(0)
                continue
            sub, item, key = queue.popleft()
            if sub is None:
                continue
            if sub is _AWAIT:
                await item
                continue
            sub.pending -= 1
            if sub.last_entry is not None and sub.last_entry[1] is item:
                sub.last_entry = None
            await deliver(sub, item, key)

    def pending(self) -> int:
        """Entries posted or queued and not yet delivered."""
        return len(self._inbox) + len(self._queue) + sum(s.handover.pending() for s in self.streams)

    def close(self) -> None:
        self._closed = True
        self.streams.clear()
        self._queue.clear()
        self._inbox.clear()
