"""Stream subscriptions: a Zenoh channel, read by a thread of its own, handed to the loop in batches.

``Bus.subscribe(..., stream=True)`` declares its Zenoh subscriber on a bounded
``zenoh.handlers.FifoChannel`` that Zenoh's thread fills without the GIL. A
:class:`ChannelReader` thread drains it and hands each batch to the loop with one
``call_soon_threadsafe`` (:class:`HandOver`); the loop then validates every message as for
any subscription. The subscription's own samples keep their order, but not their order
against the bus's other subscriptions: right for a bus with one subscription
(``minibus echo``, the recorder), never for a service, whose phases rely on the order of
ticks, acknowledgements and commands (those use the bus's inline callbacks).

Bounded: the channel holds :data:`CHANNEL` samples and is kept drained (a full channel
would block the session's receiving thread); the policy applies in the hand-over
(``fifo``: at most ``maxsize`` samples and :data:`MAX_BYTES` of payload wait, newer ones
are dropped and counted; ``latest``: the newest only); the loop takes :data:`TURN` a turn.
"""

from __future__ import annotations

import asyncio
import collections
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import zenoh

if TYPE_CHECKING:
    from minibus.log import Logger

T = TypeVar("T")  #: what a stream hands over per sample (``convert``'s result)

CHANNEL = 1024  #: samples Zenoh's channel of one stream subscription holds
TURN = 1024  #: samples the loop accepts per turn at most
MAX_BYTES = 32 << 20  #: payload bytes that may wait in one hand-over (fifo); newer samples beyond are dropped


class HandOver(Generic[T]):
    """What a reader thread took from Zenoh and the loop has not accepted yet.

    ``put(batch)`` (the reader thread) applies the policy at once and never blocks (but
    for a short lock); ``accept(items, dropped)`` then runs on the loop's thread with at
    most :data:`TURN` items, ``dropped`` counting the samples the policy dropped since the
    last call (counters stay on the loop's thread). ``room()`` (called on the reader
    thread) says how many more samples the subscription may hold (``fifo``).
    """

    def __init__(
        self,
        loop: asyncio.AbstractEventLoop,
        accept: Callable[[list[T], int], None],
        *,
        latest: bool,
        room: Callable[[], int],
        size: Callable[[T], int] | None = None,
        max_bytes: int = MAX_BYTES,
    ) -> None:
        self._loop, self._accept, self._latest, self._room = loop, accept, latest, room
        self._size, self.max_bytes = size or (lambda item: 0), max_bytes
        self._lock = threading.Lock()
        self._staged: collections.deque[T] = collections.deque()
        self._bytes = 0  # of what is staged (``size`` of each item)
        self._dropped = 0
        self._scheduled = False
        self.closed = False

    def put(self, batch: list[T]) -> None:
        with self._lock:
            staged = self._staged
            if self._latest:
                self._dropped += len(staged) + len(batch) - 1  # superseded before the loop saw them
                staged.clear()
                staged.append(batch[-1])
                self._bytes = self._size(batch[-1])
            else:
                room = self._room() - len(staged)
                size, budget = self._size, self.max_bytes - self._bytes
                fits: list[T] = []
                for item in batch:  # in order, each that has room in count and in bytes
                    n = size(item)  # (one item always fits an empty hand-over, whatever its size)
                    if len(fits) < room and (n <= budget or (not staged and not fits)):
                        fits.append(item)
                        budget -= n
                    else:
                        self._dropped += 1
                self._bytes = self.max_bytes - budget
                staged.extend(fits)
            if self._scheduled or self.closed:
                return
            self._scheduled = True
        try:
            self._loop.call_soon_threadsafe(self._take)
        except RuntimeError:  # the loop is closed: the bus is gone
            self.closed = True

    def _take(self) -> None:
        with self._lock:
            staged = self._staged
            items = [staged.popleft() for _ in range(min(len(staged), TURN))]
            self._bytes -= sum(map(self._size, items)) if not self._latest else self._bytes
            dropped, self._dropped = self._dropped, 0
            more = bool(staged)
            self._scheduled = more
        if self.closed:
            return
        self._accept(items, dropped)
        if more:
            self._loop.call_soon(self._take)  # after whatever else is ready

    def pending(self) -> int:
        return len(self._staged)

    def close(self) -> None:
        self.closed = True
        with self._lock:
            self._staged.clear()
            self._bytes = 0


class ChannelReader(Generic[T]):
    """A Zenoh subscriber on a ``FifoChannel`` and the thread that drains it.

    ``convert(sample)`` (on the reader thread) turns a sample into what ``deliver(batch)``
    gets, a list of at most :data:`CHANNEL` of them in arrival order. ``close(timeout)``
    undeclares the subscriber and joins the thread (bounded). The thread never raises: an
    unexpected error is logged (``stream_reader_failed``), kept in :attr:`error`, and
    ends it, undeclaring the subscriber (a channel left undrained would block Zenoh).

    What zenoh-python does on undeclare (``src/handlers.rs``, ``src/pubsub.rs``, 1.10):
    undeclaring the subscriber drops the channel's sender; ``recv()`` then returns what is
    still buffered and raises ``ZError`` ("channel is empty and closed"), as does
    ``try_recv()`` (``None`` only while the channel is open and empty). So the thread
    blocks in the *handler's* ``recv()`` (``subscriber.handler``), never the subscriber's:
    ``Subscriber.recv`` holds a borrow of the subscriber while it waits, and ``undeclare``
    from another thread would then fail with ``RuntimeError: Already borrowed`` and the
    thread would never end. Closing the session ends the channel the same way.
    """

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        convert: Callable[[zenoh.Sample], T],
        deliver: Callable[[list[T]], None],
        *,
        log: Logger,
        name: str = "stream",
        allowed_origin: Any = None,
        capacity: int = CHANNEL,
    ) -> None:
        self.key, self._convert, self._deliver, self._log = key, convert, deliver, log
        self.error: BaseException | None = None
        self._lock = threading.Lock()
        kwargs = {} if allowed_origin is None else {"allowed_origin": allowed_origin}
        self._sub: zenoh.Subscriber[zenoh.handlers.Handler[zenoh.Sample]] | None = session.declare_subscriber(
            key, zenoh.handlers.FifoChannel(capacity), **kwargs
        )
        self._handler = self._sub.handler  # read this, not the subscriber (see the class docstring)
        self._batch = capacity
        self._thread = threading.Thread(target=self._run, name=f"{name}-reader", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        recv, try_recv, convert, deliver = self._handler.recv, self._handler.try_recv, self._convert, self._deliver
        limit = self._batch
        try:
            while True:
                try:
                    sample = recv()  # waits without the GIL
                except zenoh.ZError:  # undeclared (or the session closed) and drained: the end
                    return
                batch = [convert(sample)]
                ended = False
                while len(batch) < limit:
                    try:
                        more = try_recv()
                    except zenoh.ZError:
                        ended = True
                        break
                    if more is None:
                        break
                    batch.append(convert(more))
                deliver(batch)
                if ended:
                    return
        except BaseException as exc:  # noqa: BLE001 - a thread must not raise into nowhere
            self.error = exc
            self._undeclare()  # a channel nobody drains would fill and block the session's receiving thread
            try:
                self._log.error("stream_reader_failed", key=self.key, error=f"{type(exc).__name__}: {exc}")
            except Exception:  # noqa: BLE001 - the log itself is gone (interpreter exit)
                pass

    def _undeclare(self) -> None:
        with self._lock:
            sub, self._sub = self._sub, None
        if sub is not None:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 - already gone with the session
                pass

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def close(self, timeout: float = 1.0) -> bool:
        """Undeclare and join; ``False`` if the thread did not end within ``timeout``."""
        self._undeclare()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)
        ended = not self._thread.is_alive()
        if not ended:
            self._log.warning("stream_reader_stuck", key=self.key, timeout=timeout)
        return ended
