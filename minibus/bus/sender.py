"""Publishing off the event loop: one ordered sender per Zenoh session.

A put is written directly while the session's transmit queue is known to be idle (a
budget of :data:`DIRECT_BUDGET` bytes, renewed by a probe query that proves the queue
drained), else it is queued for the :class:`Sender`'s thread, which keeps the order of
every put of the session. What waits is bounded in count and bytes: beyond the bound a
put is dropped and counted (``False``), never blocking the loop. :meth:`Sender.close`
flushes for a bounded time.
"""

from __future__ import annotations

import queue
import secrets
import threading
import time
from typing import Any, Protocol

import zenoh

from minibus.bus import waiting

# -- publishing off the loop -------------------------------------------------------------


class Putter(Protocol):
    """What the sender puts a payload with: a ``zenoh.Publisher``, a :class:`_RawPut`, the
    remote publisher of a :class:`~minibus.bus.local.LocalHub`'s bus."""

    def put(self, payload: bytes | str, /) -> object: ...


class _RawPut:
    """A key and a session, put like a publisher (``Bus.publish_raw`` through the sender)."""

    __slots__ = ("session", "key")

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.session, self.key = session, key

    def put(self, payload: bytes | str) -> None:
        self.session.put(self.key, payload, congestion_control=zenoh.CongestionControl.BLOCK)


#: bytes (payload + key + PUT_OVERHEAD each) a session may put directly since the router last
#: proved it read its link: a quarter of what Zenoh's own transmit queue holds by default
#: (``transport/link/tx/queue/size/data`` 2 batches of ``batch_size`` 65,535 bytes), not
#: counting the kernel's socket buffers (measured: about 4 MB on loopback)
DIRECT_BUDGET = 32 << 10
DIRECT_MAX = 8 << 10  #: bytes of a put counted at most for a direct put (larger: the thread)
PUT_OVERHEAD = 64  #: bytes counted per put beyond its payload and key (Zenoh's framing, generously)
PROBE_COST = 128  #: bytes counted for a probe query
#: the probe's key, with a random chunk per sender: no queryable serves it (no wildcard matches
#: a chunk that starts with "@", and nobody can guess it), so the router answers it itself, at
#: once, and no one else can answer it (with replies that would cross the link for nothing)
PROBE_KEY = "@minibus-{token}/probe"
PROBE_TIMEOUT = 10.0  #: s; a probe unanswered by then proves nothing


def _ignore(_reply: zenoh.Reply) -> None:
    pass


class Sender:
    """The puts of one Zenoh session, in the order they were asked for: made at once on the
    caller's (the loop's) thread while that cannot block, else by a thread of its own.

    :meth:`put` puts *directly* when nothing waits for or is in the thread (so nothing
    asked for earlier can be overtaken), the payload is at most :data:`DIRECT_MAX` bytes,
    and the bytes put since the router last proved it had read this session's link stay
    within ``budget`` (:data:`DIRECT_BUDGET`; see "Publishing" in this module's docstring
    for the proof, a *probe*, and what the rule guarantees). Anything else goes through
    :meth:`send`: the thread's backlog.

    ``send(publisher, payload)`` returns at once while fewer than ``max_pending`` messages
    (``max_bytes``) wait; when the backlog is full it waits for room, at most
    ``block_timeout`` seconds (a burst is slowed down, not lost); a backlog still full
    then means the router has stalled: ``send`` returns ``False`` (nothing sent) at once
    until the backlog has halved. The thread starts with the first message it is handed.
    ``close(timeout)`` sends what is pending, then ends the thread (within ``timeout``,
    or abandons it: it is a daemon, blocked in Zenoh on a dead router).

    ``session``: the session the puts go to, asked for probes; without one every put
    goes through the thread. One sender per session: the buses sharing a session share
    its sender (``Bus(sender=...)``, or the session's own, made by the first bus on it
    that publishes), hence its order and its budget.
    """

    def __init__(
        self,
        name: str,
        max_pending: int = 10_000,
        max_bytes: int = 16 << 20,
        block_timeout: float = 0.5,
        *,
        session: zenoh.Session | None = None,
        budget: int = DIRECT_BUDGET,
    ) -> None:
        self.name = name
        self.max_pending, self.max_bytes, self.block_timeout = max_pending, max_bytes, block_timeout
        self.session, self.budget = session, budget
        # (seq, publisher, payload, cost, id(owner)) per put; None ends the thread
        self._queue: queue.SimpleQueue[tuple[int, Putter, bytes | str, int, int] | None] = queue.SimpleQueue()
        self._pending = 0
        self._bytes = 0
        self._lock = threading.Lock()
        self._room = threading.Condition(self._lock)
        self.stalled = False  #: the backlog stayed full for block_timeout: drop until it halves
        self._seq = 0  # messages handed to the thread
        self._discard_upto = 0  # messages handed to the thread before discard(): not sent
        self._discarded: dict[int, int] = {}  # the same, per owner (id) that discarded its own
        self._by_owner: dict[int, int] = {}  # messages waiting, per owner (id)
        self.failed = 0
        self.direct = 0  #: puts made on the caller's thread
        self.queued = 0  #: puts handed to the thread
        self.probes = 0  #: probes sent
        # bytes (payload + key + PUT_OVERHEAD a put) handed to Zenoh, directly or by the
        # thread; written only by whoever may put now (the caller while nothing is pending,
        # else the thread): never by both at once
        self._written = 0
        self._read = 0  # _written up to the last probe the router answered: bytes it has read
        self._probe: int | None = None  # _written when the outstanding probe was sent
        self._owner: int | None = None  # the thread that may put directly (the first to put: the loop's)
        self._thread: threading.Thread | None = None
        self._probe_key = PROBE_KEY.format(token=secrets.token_hex(8))

    @property
    def started(self) -> bool:
        """Whether the thread was ever needed (and started)."""
        return self._thread is not None

    @property
    def unread(self) -> int:
        """Bytes put since the last proof that the router read this session's link."""
        return self._written - self._read

    def put(self, publisher: Putter, payload: bytes | str, key_len: int = 0, owner: Any = None) -> bool:
        """Put ``payload`` with ``publisher`` (anything with a ``put``) directly if that
        cannot block and cannot overtake what was asked for before, else hand it to the
        thread (:meth:`send`); ``False``: dropped, the backlog is stalled. ``owner``: who
        asked (a bus), for :meth:`discard`."""
        cost = len(payload) + key_len + PUT_OVERHEAD
        if (
            not self._pending
            and self.session is not None
            and cost <= DIRECT_MAX
            and self._written + cost + PROBE_COST - self._read <= self.budget
        ):
            ident = threading.get_ident()
            if self._owner is None:
                self._owner = ident
            if ident == self._owner:
                try:
                    publisher.put(payload)
                except Exception:  # noqa: BLE001 - undeclared on close, session gone: as on the thread
                    self.failed += 1
                self._written += cost
                self.direct += 1
                if self._probe is None and self._written - self._read >= self.budget // 2:
                    self._send_probe()  # within budget: it cannot block either
                return True
        return self.send(publisher, payload, cost, owner)

    def send(self, publisher: Putter, payload: bytes | str, cost: int | None = None, owner: Any = None) -> bool:
        """Hand ``payload`` to the thread (see the class docstring)."""
        size = len(payload)
        if cost is None:
            cost = size + PUT_OVERHEAD
        with self._lock:
            if self._full(size):
                # a burst: wait for room (back-pressure, nothing lost) but only so long; a
                # backlog that stays full means the router has stalled: drop, do not freeze
                if self.stalled or not self._room.wait_for(lambda: not self._full(size), self.block_timeout):
                    self.stalled = True
                    return False
            self._pending += 1
            self._bytes += size
            self._seq += 1
            self.queued += 1
            self._by_owner[id(owner)] = self._by_owner.get(id(owner), 0) + 1
            self._queue.put((self._seq, publisher, payload, cost, id(owner)))
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name=f"{self.name}-sender", daemon=True)
                self._thread.start()
        return True

    def _full(self, size: int) -> bool:
        return self._pending >= self.max_pending or (self._pending > 0 and self._bytes + size > self.max_bytes)

    def _send_probe(self) -> None:
        """Ask the router a query that it answers only after reading everything put before
        it (same link, same priority queue, answered by the router itself): its answer
        moves ``_read`` up to ``_written`` now. One probe at a time."""
        session = self.session
        if session is None:  # nobody to ask (the callers check first): no proof
            return
        mark = self._written
        sent = time.monotonic()
        self._probe = mark

        def answered() -> None:  # a Zenoh thread: the router's final reply, or the timeout
            if time.monotonic() - sent < PROBE_TIMEOUT * 0.9:  # the router's answer, not the timeout
                if mark > self._read:
                    self._read = mark
            self._probe = None

        try:
            session.get(
                self._probe_key,
                zenoh.handlers.Callback(_ignore, answered, indirect=False),
                timeout=PROBE_TIMEOUT,
                priority=zenoh.Priority.DATA,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
        except Exception:  # noqa: BLE001 - a closed session: no proof, puts go through the thread
            self._probe = None
            return
        self._written += PROBE_COST
        self.probes += 1

    def discard(self, owner: Any = None) -> int:
        """Never send what waits now (a stopped clock's ticks): everything, or only what
        ``owner`` asked for (the other buses of a shared session keep theirs); return how
        many. A direct put was sent when it was asked for: nothing of it waits."""
        with self._lock:
            if owner is None:
                self._discard_upto = self._seq
                return self._pending
            self._discarded[id(owner)] = self._seq
            return self._by_owner.get(id(owner), 0)

    @property
    def pending(self) -> int:
        return self._pending

    def _run(self) -> None:
        get = self._queue.get
        while True:
            item = get()
            if item is None:
                return
            seq, publisher, payload, cost, owner = item
            try:
                if seq > self._discard_upto and seq > self._discarded.get(owner, 0):
                    publisher.put(payload)
            except Exception:  # noqa: BLE001 - undeclared on close, session gone: nothing to send to
                self.failed += 1
            self._written += cost  # only this thread writes it while something is pending
            if self.session is not None and self._queue.empty() and self._probe is None and self._written > self._read:
                # the backlog is empty: prove the router reads, so that the caller's next
                # puts may be direct again (sent before this one stops counting as pending)
                self._send_probe()
            with self._lock:
                self._pending -= 1
                self._bytes -= len(payload)
                left = self._by_owner[owner] - 1
                if left:
                    self._by_owner[owner] = left
                else:
                    del self._by_owner[owner]
                if self.stalled and self._pending <= self.max_pending // 2 and self._bytes <= self.max_bytes // 2:
                    self.stalled = False
                self._room.notify()

    def flush(self, timeout: float) -> bool:
        """Wait (bounded) until every message asked for has been handed to Zenoh."""
        return waiting.poll(lambda: not self._pending, timeout, 0.001)

    def close(self, timeout: float = 2.0) -> None:
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout)


#: the :class:`Sender` of each session that buses share without being handed one:
#: id(session) -> [session, sender, buses using it]
_SESSION_SENDERS: dict[int, list[Any]] = {}


def _session_sender(session: zenoh.Session, name: str) -> Sender:
    """The sender of ``session``, shared by every bus on it that was not handed one (one
    order and one budget of direct puts per session); released by :func:`_release_sender`."""
    entry = _SESSION_SENDERS.get(id(session))
    if entry is None or entry[0] is not session:  # none yet, or an id reused by another session
        entry = _SESSION_SENDERS[id(session)] = [session, Sender(name, session=session), 0]
    entry[2] += 1
    sender: Sender = entry[1]
    return sender


def _release_sender(session: zenoh.Session, sender: Sender) -> None:
    """A bus is done with its session's sender: the last one ends its thread (bounded)."""
    entry = _SESSION_SENDERS.get(id(session))
    if entry is None or entry[1] is not sender:
        sender.close(0.5)
        return
    entry[2] -= 1
    if entry[2] <= 0:
        del _SESSION_SENDERS[id(session)]
        sender.close(0.5)
