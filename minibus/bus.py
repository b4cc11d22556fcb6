"""The bus layer: Zenoh sessions from config, and a typed, validated publish/subscribe API.

Sessions
    :class:`BusSettings` (the ``bus:`` section of ``config/robot.yaml``) selects one of
    three modes. ``embedded`` (default): the supervisor runs a Zenoh router listening on
    ``endpoint`` (``tcp/127.0.0.1:7447``) and every service connects to it as a client;
    nothing else has to be installed. ``client``: connect to an external router
    (``zenohd``) at ``connect``. ``peer``: peer mode with explicit ``listen``/``connect``
    endpoints. Multicast scouting is off unless ``multicast_scouting`` is true.

Threads
    Zenoh calls subscriber and queryable callbacks on its own network threads (inline,
    see :func:`_inline`, so samples keep their order across subscriptions). The only
    hand-over into asyncio is :meth:`Mailbox.post` (``loop.call_soon_threadsafe``). Each
    subscription has a bounded queue and a policy: ``latest`` keeps only the newest
    pending sample (sensor streams), ``fifo`` keeps them all up to ``maxsize`` and drops
    newer ones beyond that (commands). Before the loop accepts them, the samples Zenoh's
    threads leave are bounded too (a subscription's own at ``max(maxsize, 1024)``, its
    policy's bound, so a flood on one key cannot crowd out another's as long as that many
    entries fit in the byte bound; all of them at ``Mailbox.INBOX_BYTES``, 8 MiB counting
    200 bytes an entry beside its payload): a flood faster than the loop validates drops
    new samples on Zenoh's thread, counted in ``dropped`` and logged (``inbox_overflow``). One consumer task per bus hands messages to their
    handlers in arrival order, one at a time, so a service's handlers never race. When
    that consumer is idle (nothing queued, no handler running), a message for a sync
    handler is handed to it by the drain itself, without waking the task: same order,
    one loop iteration less. A sample published by this process's own loop (services
    sharing one session: ``minibus.run.inprocess``) is posted with ``call_soon``, without the
    self-pipe of ``call_soon_threadsafe``.

    A *stream* subscription (``subscribe(..., stream=True)``, :mod:`minibus.bus.stream`) is the
    exception: its Zenoh subscriber is a bounded ``FifoChannel`` that a reader thread of
    its own drains (blocked in ``recv()`` without the GIL), handing each batch to the loop
    with one ``call_soon_threadsafe``; the loop validates every message as for any
    subscription, and the policy applies already on the reader thread (a slow loop never
    blocks Zenoh's receiving thread: newer samples beyond ``maxsize``, or beyond
    ``minibus.bus.stream.MAX_BYTES`` of payload waiting, are dropped and counted, ``latest``
    keeps the newest; a payload over ``max_payload`` is not copied). Its messages keep their own order, not their
    order against the bus's other subscriptions: for a bus with one subscription
    (``minibus echo``) or a high-rate stream, never for a stepped service. ``close()``
    undeclares it and joins its thread (bounded).

Publishing
    :meth:`Bus.publish` never blocks the loop. Zenoh's ``BLOCK`` congestion control (a
    lost tick or acknowledgement would stall a lock-stepped run) blocks a ``put`` once the
    session's transmit queue is full, i.e. once the router has left unread what the
    kernel's socket buffers and Zenoh's batches hold; a blocked loop would freeze the
    service's handlers, timers and heartbeat. So every put goes through the session's
    :class:`Sender`, which makes it in one of two ways, keeping the order the bus asked
    for (one sender per session: the buses on a session share it, its order and its
    budget, whether a group process hands it to them or the first bus to publish makes
    it; a bus's :meth:`~Bus.discard_pending` drops only its own waiting puts):

    * *directly*, on the loop's thread (no hand-over, no thread wake-up), when nothing waits
      for or is in the sender's thread (so it cannot overtake an earlier publication: the
      thread counts a message pending until its put has returned, and the loop, the only
      producer, adds nothing meanwhile), the payload is small (:data:`DIRECT_MAX`), and the bytes put
      since the last *proof that the router reads this session's link* stay within
      :data:`DIRECT_BUDGET` (32 KiB, a quarter of Zenoh's default transmit queue alone:
      2 batches of 64 KiB per priority; the loopback socket buffers add megabytes);
    * else by the sender's thread (started only when first needed), as before: at most
      10,000 messages (16 MB) wait; a publish beyond that waits for room at most 0.5 s,
      and while the backlog stays full (a stalled router) messages are dropped and counted
      (``dropped``).

    The proof is a *probe*: a query on :data:`PROBE_KEY` (a random chunk per sender, which
    no wildcard matches and no one can guess), which no queryable serves, so the router
    answers it itself. It is sent on the same link and at the same priority
    (``DATA``, ``BLOCK``, not express) as the puts, so it sits behind them in Zenoh's
    queue and in the socket, and the router's one reader of the link handles it after
    them: its answer means the router has read and routed everything put before it.
    A probe goes out when half the budget is used, from the loop (within budget it cannot
    block either), or from the thread when its backlog has just emptied; one at a time;
    an answer later than 0.9 x :data:`PROBE_TIMEOUT` is taken for the timeout and proves
    nothing (a probe that Zenoh ends early because its link closed is taken for an
    answer: harmless, a new link starts with empty queues).

    What this guarantees: a direct put cannot block, as long as Zenoh's transmit queue
    for the data priority holds at least the budget (the defaults: 4x), whatever the
    router does after the last answered probe: stopped (SIGSTOP), or its reader of this
    link blocked on a full egress to a slow subscriber (a router in that state may still
    forward other sessions' samples to us: those are no proof, and are not taken for one).
    What it does not: that the put is *delivered* (a subscriber's queue may still drop a
    ``DROP`` sample, as before), nor anything with a ``bus.zenoh`` that shrinks
    ``transport/link/tx/batch_size`` or the data queue below the budget, nor for a router
    that does not answer the probe (a router whose access control drops the query; the
    ACL ``minibus security init`` writes lets it through:
    ``tests/functional/test_security_probe.py``): then, past the first budget, every put
    goes through the thread as before the direct path existed. Puts from a thread other than the first one to publish (the loop's) go
    through the thread too.

Validation
    Payloads are decoded with the subscription's pydantic model and the robot's
    :class:`~minibus.bus.schemas.Vocabulary`. An invalid payload (not JSON, wrong schema, out
    of range, unknown name) is dropped with a ``payload_rejected`` warning naming the key
    and the reason, and counted in :attr:`BusStats.rejected`; it never raises. The
    warning is logged for the 1st, 2nd, 4th, 8th, ... reject on a key (with ``count``),
    so a flood of garbage is visible but cannot drown the log. A payload over
    ``max_payload`` bytes is rejected before it is copied or decoded, and a valid message
    is then checked for plausibility by ``guard`` (a service sets it from
    :mod:`minibus.bus.trust`: steps near its clock's, bounded finite values): an implausible
    message is a reject like an invalid one. Messages are immutable: the buses of one
    process that receive the same payload as the same model with the same vocabulary
    share one validated message (every payload is validated once per process, not once
    per subscriber; rejects are never shared); ``guard`` still runs on every bus.
"""

from __future__ import annotations

import asyncio
import collections
import enum
import inspect
import json
import queue
import secrets
import threading
import time
from dataclasses import dataclass
from typing import Any, Awaitable, Callable, Literal, TypeVar

import zenoh
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from minibus.bus import threadstate, waiting
from minibus.errors import UserError
from minibus.bus.keys import Keys
from minibus.log import get_logger
from minibus.bus.schemas import Message, Vocabulary
from minibus.bus.stream import ChannelReader, HandOver

M = TypeVar("M", bound=Message)
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MAX_REPLY = 1 << 20  #: bytes of a query reply a bus without ``max_payload`` (a tool's) still decodes
#: Zenoh config paths that only a router may carry: on a service's session they would make
#: it deny, or demand, what its router does not (a silent deadlock of the whole robot).
ROUTER_ONLY = ("access_control", "transport/auth/usrpwd/dictionary_file",
               "transport/link/tls/listen_certificate", "transport/link/tls/listen_private_key")


# -- settings and sessions --------------------------------------------------------------


class BusSettings(BaseModel):
    """How a process joins the Zenoh network (the ``bus:`` config section)."""

    model_config = ConfigDict(extra="forbid")

    mode: Literal["embedded", "client", "peer"] = "embedded"
    endpoint: str = Field(DEFAULT_ENDPOINT, description="the embedded router's listen endpoint")
    connect: list[str] = Field(default_factory=list, description="routers/peers to connect to")
    listen: list[str] = Field(default_factory=list, description="endpoints a peer listens on")
    multicast_scouting: bool = False
    zenoh: dict[str, Any] = Field(
        default_factory=dict,
        description="extra Zenoh config entries of the service and tool sessions, path -> value",
    )
    router_zenoh: dict[str, Any] = Field(
        default_factory=dict,
        description="extra Zenoh config entries of the embedded router only (access_control, auth, ...)",
    )
    security: str | None = Field(
        None, description="a directory made by `minibus security init`: mutual TLS (or user/password) "
                          "and the router's access control; tcp/ endpoints become tls/")

    @field_validator("zenoh")
    @classmethod
    def _no_router_entries(cls, value: dict[str, Any]) -> dict[str, Any]:
        for path in value:
            for prefix in ROUTER_ONLY:
                if path == prefix or path.startswith(prefix + "/"):
                    raise ValueError(f"{path!r} configures the router, not the services' sessions "
                                     f"(where it would cut every service off the bus): put it in "
                                     f"bus.router_zenoh, or use bus.security")
        return value

    @model_validator(mode="after")
    def _secure_endpoints(self) -> "BusSettings":
        if self.security is not None:
            from minibus.bus.secdir import SecurityDir

            sec = SecurityDir.load(self.security)
            self.security = str(sec.path)  # absolute: children and tools resolve it alike
            self.endpoint = sec.secure_endpoint(self.endpoint)
            self.connect = [sec.secure_endpoint(e) for e in self.connect]
            self.listen = [sec.secure_endpoint(e) for e in self.listen]
        return self

    @field_validator("endpoint", "connect", "listen")
    @classmethod
    def _endpoints(cls, value):
        for ep in [value] if isinstance(value, str) else value:
            if "/" not in ep or not ep.split("/", 1)[1]:
                raise ValueError(f"endpoint {ep!r} is not of the form proto/address:port")
        return value

    def connect_endpoints(self) -> list[str]:
        """Where a service of this robot connects."""
        if self.mode == "embedded":
            return self.connect or [self.endpoint]
        return list(self.connect)


def zenoh_config(settings: BusSettings, role: Literal["router", "service"] = "service",
                 identity: str | None = None) -> zenoh.Config:
    """Build the ``zenoh.Config`` for a router (the supervisor's) or a service session.

    ``settings.zenoh`` applies to service sessions only, ``settings.router_zenoh`` to the
    router only. With ``settings.security`` the session presents ``identity`` (a service
    name, ``supervisor`` or ``operator``; see :mod:`minibus.run.security`)."""
    secured: dict[str, Any] = {}
    if settings.security is not None:
        from minibus.bus.secdir import SecurityDir

        sec = SecurityDir.load(settings.security)
        if role == "router":
            secured = sec.router_entries()
        elif identity is None:
            raise ValueError("a session of a secured bus needs an identity")
        else:
            secured = sec.session_entries(identity)
    conf = zenoh.Config()
    if role == "router":
        conf.insert_json5("mode", '"router"')
        conf.insert_json5("listen/endpoints", json.dumps([settings.endpoint, *settings.listen]))
        if settings.connect:
            conf.insert_json5("connect/endpoints", json.dumps(settings.connect))
    elif settings.mode == "peer":
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("listen/endpoints", json.dumps(settings.listen))
        conf.insert_json5("connect/endpoints", json.dumps(settings.connect))
    else:
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps(settings.connect_endpoints()))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(settings.multicast_scouting))
    if not settings.multicast_scouting:  # nothing to wait for: open at once, not after 0.5 s
        conf.insert_json5("scouting/delay", "0")
    extra = settings.router_zenoh if role == "router" else settings.zenoh
    for path, value in {**secured, **extra}.items():
        try:
            conf.insert_json5(path, json.dumps(value))
        except zenoh.ZError as exc:
            where = "bus.router_zenoh" if path in extra and role == "router" else "bus.zenoh" if path in extra \
                else f"bus.security {settings.security}"
            raise UserError(f"{where}: invalid Zenoh entry {path!r}: {str(exc).split(' at /', 1)[0]}") from None
    return conf


def open_session(settings: BusSettings, role: Literal["router", "service"] = "service",
                 identity: str | None = None) -> zenoh.Session:
    """Open a Zenoh session; an unreachable router or a busy port is a :class:`UserError`.

    With security on, a router that refuses the session (no certificate, another CA, a
    wrong password) looks the same as no router: the message says both."""
    try:
        return zenoh.open(zenoh_config(settings, role, identity))
    except zenoh.ZError as exc:
        text = str(exc).split(" at /", 1)[0]
        if settings.security is not None and role != "router":
            where = ", ".join(settings.connect_endpoints() or settings.listen) or "(no endpoint)"
            raise UserError(f"no Zenoh router reachable at {where} that accepts identity {identity!r} of "
                            f"{settings.security} ({text}); is it running, with this security directory?") from None
        if role == "router":
            raise UserError(f"cannot start the embedded Zenoh router on {settings.endpoint} ({text}); "
                            "is another `minibus up` running? choose another bus.endpoint") from None
        where = ", ".join(settings.connect_endpoints() or settings.listen) or "(no endpoint)"
        raise UserError(f"no Zenoh router reachable at {where} ({text}); is it running? "
                        "(`minibus up` embeds one; --connect ENDPOINT picks another)") from None


# -- the thread -> asyncio hand-over ----------------------------------------------------


def _inline(callback: Callable[[Any], None]) -> zenoh.handlers.Callback:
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


Handler = Callable[..., Awaitable[None] | None]


class _Oversize(int):
    """The size of a payload over the bus's cap, posted instead of its bytes."""

    def __len__(self) -> int:
        return int(self)


class Subscription:
    """One typed subscription: its key, model, handler and bounded queue."""

    def __init__(self, bus: "Bus", key: str, model: type[Message] | None, handler: Handler,
                 policy: Policy, maxsize: int, kind: Literal["message", "liveliness", "query"] = "message",
                 with_key: bool = False) -> None:
        self.bus, self.key, self.model, self.handler = bus, key, model, handler
        self.policy, self.maxsize, self.kind, self.with_key = Policy(policy), maxsize, kind, with_key
        self.is_async = inspect.iscoroutinefunction(handler)
        #: a message for a sync handler: the drain may validate it and hand it over itself
        self.fast = kind == "message" and not self.is_async
        self.pending = 0
        self.overflows = 0
        self.last_entry: list | None = None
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
_DECODED: dict[int, tuple[Vocabulary, dict[tuple, Message]]] = {}
_DECODED_MAX = 2048


def _decoded_for(vocabulary: Vocabulary) -> dict[tuple, Message]:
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

    def __init__(self, loop: asyncio.AbstractEventLoop, stats: BusStats, log,
                 decode: Callable[[str, bytes, type], Any] | None = None,
                 direct: Callable[[Subscription, Any, str], Awaitable[None] | None] | None = None,
                 check: Callable[[str, Any], Any] | None = None) -> None:
        self._loop, self._stats, self._log = loop, stats, log
        self._decode = decode
        self._check = check  # a message validated by its local publisher (minibus.bus.local): guard only
        # hands an accepted entry of a sync handler to it at once when the consumer is idle
        # (nothing queued, nothing running): one loop iteration less per message, same order
        self._direct = direct
        self._idle = False
        self._thread = threading.get_ident()  # the loop's thread (the mailbox is made in the loop)
        self._queue: collections.deque[list] = collections.deque()
        self._wake = asyncio.Event()
        self._closed = False
        # posted by Zenoh threads, not yet accepted by the loop; one call_soon_threadsafe
        # drains every sample posted while it was pending (deque appends/pops are atomic)
        self._inbox: collections.deque[tuple] = collections.deque()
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
        decode, direct = self._decode, self._direct
        fast = decode is not None and direct is not None  # a bus's mailbox (not a bare one, in tests)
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
                if fast and sub.fast and not local and self._idle and not queue and not self._closed:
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
        return (len(self._inbox) >= self.INBOX_MAX
                or self._posted_bytes - self._taken_bytes >= self.INBOX_BYTES)

    def _count_overrun(self) -> None:
        """Count (in ``dropped``) and log (1st, 2nd, 4th, ...) the samples dropped at a full inbox."""
        now = self.overrun
        new, self._overrun_seen = now - self._overrun_seen, now
        self._stats.dropped += new
        if now.bit_length() > (now - new).bit_length():
            self._log.warning("inbox_overflow", key=self.overrun_key, bound=self.overrun_why, dropped=now,
                              max_samples=self.INBOX_MAX, max_bytes=self.INBOX_BYTES)

    def accept_stream(self, sub: Subscription, items: list, dropped: int) -> None:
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
        if self._decode is not None and sub is not None and sub.kind == "message":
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


# -- publishing off the loop -------------------------------------------------------------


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


def _ignore(_reply) -> None:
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

    def __init__(self, name: str, max_pending: int = 10_000, max_bytes: int = 16 << 20,
                 block_timeout: float = 0.5, *, session: zenoh.Session | None = None,
                 budget: int = DIRECT_BUDGET) -> None:
        self.name = name
        self.max_pending, self.max_bytes, self.block_timeout = max_pending, max_bytes, block_timeout
        self.session, self.budget = session, budget
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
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

    def put(self, publisher, payload: bytes | str, key_len: int = 0, owner: Any = None) -> bool:
        """Put ``payload`` with ``publisher`` (anything with a ``put``) directly if that
        cannot block and cannot overtake what was asked for before, else hand it to the
        thread (:meth:`send`); ``False``: dropped, the backlog is stalled. ``owner``: who
        asked (a bus), for :meth:`discard`."""
        cost = len(payload) + key_len + PUT_OVERHEAD
        if (not self._pending and self.session is not None and cost <= DIRECT_MAX
                and self._written + cost + PROBE_COST - self._read <= self.budget):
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

    def send(self, publisher, payload: bytes | str, cost: int | None = None, owner: Any = None) -> bool:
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
        return self._pending >= self.max_pending or (self._pending and self._bytes + size > self.max_bytes)

    def _send_probe(self) -> None:
        """Ask the router a query that it answers only after reading everything put before
        it (same link, same priority queue, answered by the router itself): its answer
        moves ``_read`` up to ``_written`` now. One probe at a time."""
        mark = self._written
        sent = time.monotonic()
        self._probe = mark

        def answered() -> None:  # a Zenoh thread: the router's final reply, or the timeout
            if time.monotonic() - sent < PROBE_TIMEOUT * 0.9:  # the router's answer, not the timeout
                if mark > self._read:
                    self._read = mark
            self._probe = None

        try:
            self.session.get(self._probe_key, zenoh.handlers.Callback(_ignore, answered, indirect=False),
                             timeout=PROBE_TIMEOUT, priority=zenoh.Priority.DATA,
                             congestion_control=zenoh.CongestionControl.BLOCK)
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
            if (self.session is not None and self._queue.empty() and self._probe is None
                    and self._written > self._read):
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
_SESSION_SENDERS: dict[int, list] = {}


def _session_sender(session: zenoh.Session, name: str) -> Sender:
    """The sender of ``session``, shared by every bus on it that was not handed one (one
    order and one budget of direct puts per session); released by :func:`_release_sender`."""
    entry = _SESSION_SENDERS.get(id(session))
    if entry is None or entry[0] is not session:  # none yet, or an id reused by another session
        entry = _SESSION_SENDERS[id(session)] = [session, Sender(name, session=session), 0]
    entry[2] += 1
    return entry[1]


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


# -- the bus ----------------------------------------------------------------------------


class Bus:
    """Typed, validated publish/subscribe/query over one Zenoh session.

    Lifecycle: ``Bus(session, robot_id, vocabulary)`` only configures; ``await start()``
    binds the running loop and starts the consumer task; ``await close()`` undeclares
    everything in reverse order (and closes the session if the bus owns it).
    """

    def __init__(self, session: zenoh.Session, robot_id: str, vocabulary: Vocabulary | None = None,
                 *, log=None, owns_session: bool = False, default_maxsize: int = 1024,
                 sender: "Sender | None" = None) -> None:
        """``sender``: a :class:`Sender` shared with the other buses of one process's
        session (``minibus.run.runner.serve_all``): their puts keep one order across the buses
        (a group's one acknowledgement goes out after what each of them published), on one
        thread instead of one each; the owner of a shared sender closes it. Without one,
        the bus uses its session's (made with the first bus on it that publishes, closed
        with the last one): one order and one budget of direct puts per session."""
        self.session = session
        self.keys = Keys(robot_id)
        self.vocabulary = vocabulary or Vocabulary()
        self._context = self.vocabulary.context()
        self._decoded = _decoded_for(self.vocabulary)
        self.log = log or get_logger(robot_id=robot_id)
        self.stats = BusStats()
        self._rejected_on: dict[str, int] = {}
        self._failed_on: dict[str, int] = {}  # handler failures per key (their log is thinned out)
        self.owns_session = owns_session
        self.default_maxsize = default_maxsize
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._sender: Sender | None = sender
        self._owns_sender = sender is None
        self._subs: set[Subscription] = set()
        self._declared: list[Any] = []
        self._mailbox: Mailbox | None = None
        self._task: asyncio.Task | None = None
        self.max_payload: int | None = None  #: bytes; larger payloads are rejected undecoded
        self.guard: Callable[[Message], str | None] | None = None  #: plausibility of a valid message
        #: puts go through the sender thread (a stalled router cannot freeze the loop); off
        #: for buses on the process's own router session (minibus.run.inprocess): local puts
        #: cannot stall, and a put from the loop's thread skips the self-pipe on delivery
        self.publish_thread = True
        #: the process's :class:`~minibus.bus.local.LocalHub` when buses share one session
        #: (minibus.run.inprocess): local subscribers are served without Zenoh, remote ones over it
        self.hub: Any = None
        self.last_reason: str | None = None  #: why the last :meth:`validate` or reject refused a payload

    # lifecycle
    async def start(self) -> None:
        if self._mailbox is not None:
            return
        loop = asyncio.get_running_loop()
        self._mailbox = Mailbox(loop, self.stats, self.log, self.decode, self._dispatch, self._check_local)
        self._task = loop.create_task(self._mailbox.run(self._deliver), name="bus-mailbox")

    async def close(self) -> None:
        for sub in list(self._subs):
            sub.close()
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except Exception:  # already gone with the session
                pass
        self._declared.clear()
        if self._sender is not None:  # what was published before close still goes out (bounded)
            await asyncio.to_thread(self._sender.flush, 2.0)
            if self._owns_sender:  # the session's, shared by its buses: the last one closes it
                _release_sender(self.session, self._sender)
            self._sender = None
        for pub in self._publishers.values():
            try:
                if pub is not None:
                    pub.undeclare()
            except Exception:
                pass
        self._publishers.clear()
        if self._mailbox is not None:
            self._mailbox.close()
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except (asyncio.CancelledError, Exception):
                pass
            self._task = None
        self._mailbox = None
        if self.owns_session and not self.session.is_closed():
            self.session.close()

    # publish
    def publish(self, key: str, msg: Message) -> None:
        """Publish ``msg`` (JSON) on ``key``, reliably.

        Publishers block rather than drop when Zenoh's transmit queue is full (Zenoh's own
        default for ``put`` is to drop): a lost tick, acknowledgement or command would
        stall a lock-stepped run or make it differ from the same run with the same seed.
        """
        if self.hub is not None:  # buses sharing a session: local subscribers served directly
            self.hub.publish(self, key, msg)
            return
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK)
        self._put(pub, type(msg).__pydantic_serializer__.to_json(msg), key)

    def _remote_publisher(self, key: str):
        """The publisher of ``key`` for other sessions only (a bus of a :class:`LocalHub`)."""
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK, allowed_destination=zenoh.Locality.REMOTE)
        return pub

    def _put(self, pub, payload: bytes | str, key: str) -> None:
        """Put ``payload`` with ``pub`` (anything with a ``put``) through the session's
        :class:`Sender`: directly while that cannot block, else by its thread; every
        publication of a bus, raw ones included, keeps the order it was asked for."""
        if not self.publish_thread:  # the session is this process's own router: nothing to stall on
            pub.put(payload)
            self.stats.msgs_out += 1
            return
        sender = self._sender
        if sender is None:
            sender = self._sender = _session_sender(self.session, self.keys.robot_id)
        if sender.put(pub, payload, len(key), self):
            self.stats.msgs_out += 1
        else:
            self.stats.dropped += 1
            n = self.stats.dropped
            if n & (n - 1) == 0:
                self.log.warning("publish_stalled", key=key, pending=self._sender.max_pending, dropped=n)

    def wants(self, key: str) -> bool:
        """Whether a message on ``key`` may reach a subscriber (always, but for a bus of a
        :class:`~minibus.bus.local.LocalHub` that knows no one listens): a heartbeat nobody
        can hear need not be built."""
        return self.hub is None or self.hub.wants(key)

    def discard_pending(self) -> int:
        """Drop what :meth:`publish` was asked for but has not sent yet (e.g. the ticks of a
        clock that stops: none may go out after its stop); return how many."""
        return self._sender.discard(self) if self._sender is not None else 0

    def publish_raw(self, key: str, payload: bytes | str) -> None:
        """Publish bytes as they are (tools and tests that inject raw payloads), in order
        with :meth:`publish`."""
        if self.hub is not None:
            self.hub.publish_raw(self, key, payload.encode() if isinstance(payload, str) else bytes(payload))
            return
        self._put(_RawPut(self.session, key), payload, key)

    # subscribe
    def subscribe(self, key: str, model: type[M], handler: Callable[[M], Any], *,
                  policy: Policy | str = Policy.FIFO, maxsize: int | None = None,
                  with_key: bool = False, stream: bool = False) -> Subscription:
        """Deliver every valid ``model`` published on ``key`` to ``handler`` (sync or async).

        ``with_key=True`` calls ``handler(msg, key)``. Requires :meth:`start` first.
        ``stream=True``: a stream subscription (:mod:`minibus.bus.stream`): its own messages
        in their order, not ordered against this bus's other subscriptions, read from a
        Zenoh channel by a thread of its own (about the throughput of an ordered one under a
        flood, ``benchmarks/README.md``); the same validation, policy and counters.
        """
        mailbox = self._require_started()
        sub = Subscription(self, key, model, handler, Policy(policy), maxsize or self.default_maxsize,
                           with_key=with_key)
        wildcard = "*" in key  # a wildcard: the sample's own key is part of the message
        if stream:
            return self._subscribe_stream(sub, mailbox, wildcard)

        append = mailbox._inbox.append
        cost = Mailbox.ENTRY_COST

        def on_sample(sample: zenoh.Sample) -> None:  # Zenoh's thread: Mailbox.post, inlined
            if sub.inboxed - sub.drained >= sub.inbox_max or mailbox.full():
                # the loop is far behind this key (a flood) or all of them: drop, count; the loop logs it
                mailbox.overrun += 1
                mailbox.overrun_key = key
                mailbox.overrun_why = "key" if sub.inboxed - sub.drained >= sub.inbox_max else "inbox"
                if not mailbox._scheduled:
                    mailbox._schedule()
                return
            payload = sample.payload
            cap = self.max_payload
            n = len(payload)
            # over the cap: not copied out of Zenoh, only its size crosses into the loop
            if cap is None or n <= cap:
                item = payload.to_bytes()
                mailbox._posted_bytes += n + cost
            else:
                item = _Oversize(n)
                mailbox._posted_bytes += cost
            sub.inboxed += 1
            append((sub, item, str(sample.key_expr) if wildcard else key, False))
            if not mailbox._scheduled:  # else the pending drain takes this entry too
                mailbox._schedule()

        if self.hub is not None:  # local publishers deliver themselves: Zenoh brings only remote samples
            sub.zenoh_sub = self.session.declare_subscriber(key, _inline(on_sample),
                                                            allowed_origin=zenoh.Locality.REMOTE)
            self.hub.add(sub)
        else:
            sub.zenoh_sub = self.session.declare_subscriber(key, _inline(on_sample))
        self._subs.add(sub)
        return sub

    def _subscribe_stream(self, sub: Subscription, mailbox: Mailbox, wildcard: bool) -> Subscription:
        key = sub.key

        def convert(sample: zenoh.Sample) -> tuple:  # the reader thread
            payload = sample.payload
            cap = self.max_payload
            # over the cap: not copied out of Zenoh, only its size crosses into the loop
            item = payload.to_bytes() if cap is None or len(payload) <= cap else _Oversize(len(payload))
            return item, str(sample.key_expr) if wildcard else key

        sub.handover = HandOver(mailbox._loop, lambda items, dropped: mailbox.accept_stream(sub, items, dropped),
                                latest=sub.policy is Policy.LATEST, room=lambda: sub.maxsize - sub.pending,
                                size=lambda item: 0 if isinstance(item[0], int) else len(item[0]))
        origin = zenoh.Locality.REMOTE if self.hub is not None else None
        sub.reader = ChannelReader(self.session, key, convert, sub.handover.put, log=self.log,
                                   name=f"{self.keys.robot_id}-stream", allowed_origin=origin)
        if self.hub is not None:  # local publishers deliver themselves: Zenoh brings only remote samples
            self.hub.add(sub)
        self._subs.add(sub)
        mailbox.streams.add(sub)
        return sub

    def subscribe_liveliness(self, key: str, handler: Callable[[str, bool], Any], *,
                             history: bool = True) -> Subscription:
        """Call ``handler(token_key, alive)`` when a liveliness token appears or vanishes."""
        mailbox = self._require_started()
        sub = Subscription(self, key, None, handler, Policy.FIFO, self.default_maxsize, "liveliness")
        sub.zenoh_sub = self.session.liveliness().declare_subscriber(
            key, _inline(lambda s: mailbox.post(sub, s.kind == zenoh.SampleKind.PUT, str(s.key_expr))),
            history=history)
        self._subs.add(sub)
        return sub

    def declare_token(self, key: str) -> zenoh.LivelinessToken:
        token = self.session.liveliness().declare_token(key)
        self._declared.append(token)
        return token

    def declare_queryable(self, key: str, reply: Callable[[], Message | None]) -> None:
        """Answer ``get`` on ``key`` with ``reply()`` (run in the loop, through the mailbox)."""
        mailbox = self._require_started()
        sub = Subscription(self, key, None, reply, Policy.FIFO, self.default_maxsize, "query")
        self._declared.append(self.session.declare_queryable(key, _inline(lambda q: mailbox.post(sub, q, key))))
        self._subs.add(sub)

    async def query(self, key: str, model: type[M], timeout: float = 1.0) -> list[tuple[str, M]]:
        """Ask every queryable matching ``key``; return the valid replies."""
        cap = self.max_payload or MAX_REPLY

        def get() -> list[tuple[str, bytes]]:
            out = []
            replies = self.session.get(key, target=zenoh.QueryTarget.ALL,
                                       consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout)
            for reply in replies:
                if reply.ok is not None:
                    payload = reply.ok.payload  # over the cap: refused uncopied, as a sample is
                    out.append((str(reply.ok.key_expr),
                                payload.to_bytes() if len(payload) <= cap else _Oversize(len(payload))))
            return out

        replies = []
        for rkey, payload in await asyncio.to_thread(get):
            msg = self.decode(rkey, payload, model)
            if msg is not None:
                replies.append((rkey, msg))
        return replies

    async def alive(self, key: str, timeout: float = 1.0) -> list[str]:
        """Keys of the liveliness tokens matching ``key`` alive now."""
        def get() -> list[str]:
            return [str(r.ok.key_expr) for r in self.session.liveliness().get(key, timeout=timeout)
                    if r.ok is not None]

        return await asyncio.to_thread(get)

    # decoding and delivery (loop thread)
    def decode(self, key: str, payload: bytes, model: type[M]) -> M | None:
        """Validate ``payload`` as ``model`` and check it is plausible (``max_payload``,
        ``guard``); on failure log, count and return ``None``.

        Messages are immutable, so the subscriptions of one process that receive the same
        payload as the same model with the same vocabulary share one validated message
        (:data:`_DECODED`, a small bounded cache): every payload is validated once per
        process instead of once per subscriber. Rejects are never cached, and ``guard``
        (which depends on this bus's service) runs on every call."""
        try:
            if isinstance(payload, _Oversize) or (self.max_payload is not None and len(payload) > self.max_payload):
                reason = f"payload of {len(payload)} bytes is over the {self.max_payload or MAX_REPLY}-byte cap"
            else:
                decoded = self._decoded
                ckey = (model, payload)
                msg = decoded.get(ckey)
                if msg is None:  # model_validate_json without its Python frame (0.5 us of 1.8 here)
                    msg = model.__pydantic_validator__.validate_json(payload, context=self._context)
                    if len(decoded) >= _DECODED_MAX:
                        decoded.clear()
                    decoded[ckey] = msg
                reason = self.guard(msg) if self.guard is not None else None
                if reason is None:
                    return msg
        except ValidationError as exc:
            reason = _reason(exc)
        except Exception as exc:  # noqa: BLE001 - any undecodable payload is a reject
            reason = f"undecodable payload: {exc}"
        self.reject(key, model.__name__, reason)
        return None

    def validate(self, key: str, payload: bytes, model: type[M]) -> M | None:
        """``payload`` validated as ``model`` with this bus's vocabulary, or ``None`` (the
        reason in :attr:`last_reason`; nothing counted or logged): the validation a
        :class:`~minibus.bus.local.LocalHub` runs once on publish."""
        try:
            return model.model_validate_json(payload, context=self._context)
        except ValidationError as exc:
            self.last_reason = _reason(exc)
        except Exception as exc:  # noqa: BLE001
            self.last_reason = f"undecodable payload: {exc}"
        return None

    def _check_local(self, key: str, msg: Message) -> Message | None:
        """A message validated on publish in this process: only this bus's ``guard``."""
        reason = self.guard(msg) if self.guard is not None else None
        if reason is None:
            return msg
        self.reject(key, type(msg).__name__, reason)
        return None

    def reject(self, key: str, what: str, reason: str) -> None:
        """Count and log (1st, 2nd, 4th, ... on a key) a message refused at the edge."""
        self.stats.rejected += 1
        self.last_reason = reason
        if key not in self._rejected_on and len(self._rejected_on) >= 1024:  # invented keys: stay bounded
            self._rejected_on.clear()
        n = self._rejected_on[key] = self._rejected_on.get(key, 0) + 1
        if n & (n - 1) == 0:  # the 1st, 2nd, 4th, 8th... on a key: a flood cannot drown the log
            self.log.warning("payload_rejected", key=key, model=what, reason=reason, count=n)

    def _dispatch(self, sub: Subscription, item: Any, key: str) -> Awaitable[None] | None:
        """Call the handler of ``item``; an awaitable it returns is handed back, wrapped so
        that it too is counted and logged if it fails."""
        try:
            kind = sub.kind
            if kind == "message":  # already validated when the mailbox accepted it
                self.stats.msgs_in += 1
                result = sub.handler(item, key) if sub.with_key else sub.handler(item)
            elif kind == "query":
                try:
                    msg = sub.handler()
                    if msg is not None:
                        item.reply(key, msg.model_dump_json())  # the queryable's own key, not the query's wildcard
                finally:
                    item.drop()  # the querier is answered (or told there is nothing) at once
                return None
            else:  # liveliness
                result = sub.handler(key, item)
        except Exception:  # noqa: BLE001 - a failing handler must not kill the service
            self.handler_failed(key, sub.key)
            return None
        if result is not None and inspect.isawaitable(result):
            return self._finish(result, key, sub.key)
        return None

    async def _finish(self, result: Awaitable[None], key: str, pattern: str) -> None:
        try:
            await result
        except asyncio.CancelledError:
            raise
        except Exception:  # noqa: BLE001
            self.handler_failed(key, pattern)

    def handler_failed(self, key: str, pattern: str) -> None:
        """Count a handler's failure (in ``errors``) and log it with its traceback on the 1st,
        2nd, 4th, 8th, ... failure of the subscription ``pattern`` (with ``count``; ``key``:
        the message's own): a message that makes a handler fail, sent in a flood (on keys
        of the sender's choosing under a wildcard), must not make the service spend its time
        writing tracebacks (seen: 0.3 s each, the loop deaf for good). Call it in an
        ``except`` block."""
        self.stats.errors += 1
        n = self._failed_on[pattern] = self._failed_on.get(pattern, 0) + 1  # the service's own keys: bounded
        if n & (n - 1) == 0:
            self.log.exception("handler_failed", key=key, count=n)

    async def _deliver(self, sub: Subscription, item: Any, key: str) -> None:
        rest = self._dispatch(sub, item, key)
        if rest is not None:
            await rest

    def pending(self) -> int:
        """Messages received and not yet handed to their handlers."""
        local = self.hub.pending() if self.hub is not None else 0  # the process's local deliveries (an upper bound)
        return local + (self._mailbox.pending() if self._mailbox is not None else 0)

    def _require_started(self) -> Mailbox:
        if self._mailbox is None:
            raise RuntimeError("Bus.start() must be awaited before subscribing")
        return self._mailbox


def _reason(exc: ValidationError) -> str:
    err = exc.errors(include_url=False)[0]
    where = ".".join(str(p) for p in err.get("loc", ())) or "payload"
    return f"{where}: {err.get('msg')}" + (f" (+{exc.error_count() - 1} more)" if exc.error_count() > 1 else "")
