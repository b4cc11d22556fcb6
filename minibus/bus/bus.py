"""The typed, validated publish/subscribe API every service uses: :class:`Bus`.

Inputs: a Zenoh session (:mod:`minibus.bus.session`), the robot id and vocabulary.
``publish(key, msg)`` sends a pydantic :class:`~minibus.bus.schemas.Message` as JSON;
``subscribe(key, model, handler, policy=..., maxsize=...)`` delivers each valid message to
``handler`` on the loop, one at a time, in arrival order (:mod:`minibus.bus.mailbox`).
An invalid payload (not JSON, wrong schema, unknown name, over ``max_payload``) or an
implausible one (the ``guard`` of :mod:`minibus.bus.trust`) is rejected: logged once per
subscription and counted, never raised into a handler. A failing handler is counted and
its traceback logged (thinned out), and the next message is handled. Buses of one
process may share a session and a :class:`~minibus.bus.local.LocalHub` that delivers
between them without Zenoh. Also: liveliness tokens, queryables and queries.
"""

from __future__ import annotations

import asyncio
import inspect
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any, TypeVar, cast

import zenoh
from pydantic import ValidationError

from minibus.bus.keys import Keys
from minibus.bus.mailbox import _DECODED_MAX, BusStats, Mailbox, Policy, Subscription, _decoded_for, _inline, _Oversize
from minibus.bus.schemas import Message, Vocabulary
from minibus.bus.sender import Putter, Sender, _RawPut, _release_sender, _session_sender
from minibus.bus.session import MAX_REPLY
from minibus.bus.stream import ChannelReader, HandOver
from minibus.log import get_logger

if TYPE_CHECKING:
    from minibus.log import Logger

M = TypeVar("M", bound=Message)


# -- the bus ----------------------------------------------------------------------------


class Bus:
    """Typed, validated publish/subscribe/query over one Zenoh session.

    Lifecycle: ``Bus(session, robot_id, vocabulary)`` only configures; ``await start()``
    binds the running loop and starts the consumer task; ``await close()`` undeclares
    everything in reverse order (and closes the session if the bus owns it).
    """

    def __init__(
        self,
        session: zenoh.Session,
        robot_id: str,
        vocabulary: Vocabulary | None = None,
        *,
        log: Logger | None = None,
        owns_session: bool = False,
        default_maxsize: int = 1024,
        sender: Sender | None = None,
    ) -> None:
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
        # None: published only to local subscribers (a bus of a LocalHub), none declared
        self._publishers: dict[str, zenoh.Publisher | None] = {}
        self._sender: Sender | None = sender
        self._owns_sender = sender is None
        self._subs: set[Subscription] = set()
        self._declared: list[Any] = []
        self._mailbox: Mailbox | None = None
        self._task: asyncio.Task[None] | None = None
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
                key, congestion_control=zenoh.CongestionControl.BLOCK
            )
        self._put(pub, type(msg).__pydantic_serializer__.to_json(msg), key)

    def _remote_publisher(self, key: str) -> zenoh.Publisher:
        """The publisher of ``key`` for other sessions only (a bus of a :class:`LocalHub`)."""
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK, allowed_destination=zenoh.Locality.REMOTE
            )
        return pub

    def _put(self, pub: Putter, payload: bytes | str, key: str) -> None:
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
                self.log.warning("publish_stalled", key=key, pending=sender.max_pending, dropped=n)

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
        """Deliver every valid ``model`` published on ``key`` to ``handler`` (sync or async).

        ``with_key=True`` calls ``handler(msg, key)``. Requires :meth:`start` first.
        ``stream=True``: a stream subscription (:mod:`minibus.bus.stream`): its own messages
        in their order, not ordered against this bus's other subscriptions, read from a
        Zenoh channel by a thread of its own (about the throughput of an ordered one under a
        flood, ``benchmarks/README.md``); the same validation, policy and counters.
        """
        mailbox = self._require_started()
        sub = Subscription(
            self, key, model, handler, Policy(policy), maxsize or self.default_maxsize, with_key=with_key
        )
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
            item: bytes | _Oversize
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
            sub.zenoh_sub = self.session.declare_subscriber(
                key, _inline(on_sample), allowed_origin=zenoh.Locality.REMOTE
            )
            self.hub.add(sub)
        else:
            sub.zenoh_sub = self.session.declare_subscriber(key, _inline(on_sample))
        self._subs.add(sub)
        return sub

    def _subscribe_stream(self, sub: Subscription, mailbox: Mailbox, wildcard: bool) -> Subscription:
        key = sub.key

        def convert(sample: zenoh.Sample) -> tuple[bytes | _Oversize, str]:  # the reader thread
            payload = sample.payload
            cap = self.max_payload
            # over the cap: not copied out of Zenoh, only its size crosses into the loop
            item = payload.to_bytes() if cap is None or len(payload) <= cap else _Oversize(len(payload))
            return item, str(sample.key_expr) if wildcard else key

        sub.handover = HandOver(
            mailbox._loop,
            lambda items, dropped: mailbox.accept_stream(sub, items, dropped),
            latest=sub.policy is Policy.LATEST,
            room=lambda: sub.maxsize - sub.pending,
            size=lambda item: 0 if isinstance(item[0], int) else len(item[0]),
        )
        origin = zenoh.Locality.REMOTE if self.hub is not None else None
        sub.reader = ChannelReader(
            self.session,
            key,
            convert,
            sub.handover.put,
            log=self.log,
            name=f"{self.keys.robot_id}-stream",
            allowed_origin=origin,
        )
        if self.hub is not None:  # local publishers deliver themselves: Zenoh brings only remote samples
            self.hub.add(sub)
        self._subs.add(sub)
        mailbox.streams.add(sub)
        return sub

    def subscribe_liveliness(
        self, key: str, handler: Callable[[str, bool], Any], *, history: bool = True
    ) -> Subscription:
        """Call ``handler(token_key, alive)`` when a liveliness token appears or vanishes."""
        mailbox = self._require_started()
        sub = Subscription(self, key, None, handler, Policy.FIFO, self.default_maxsize, "liveliness")
        sub.zenoh_sub = self.session.liveliness().declare_subscriber(
            key, _inline(lambda s: mailbox.post(sub, s.kind == zenoh.SampleKind.PUT, str(s.key_expr))), history=history
        )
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

        def get() -> list[tuple[str, bytes | _Oversize]]:
            out: list[tuple[str, bytes | _Oversize]] = []
            replies = self.session.get(
                key, target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout
            )
            for reply in replies:
                if reply.ok is not None:
                    payload = reply.ok.payload  # over the cap: refused uncopied, as a sample is
                    out.append(
                        (str(reply.ok.key_expr), payload.to_bytes() if len(payload) <= cap else _Oversize(len(payload)))
                    )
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
            return [str(r.ok.key_expr) for r in self.session.liveliness().get(key, timeout=timeout) if r.ok is not None]

        return await asyncio.to_thread(get)

    # decoding and delivery (loop thread)
    def decode(self, key: str, payload: bytes | _Oversize, model: type[M]) -> M | None:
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
                msg = cast("M | None", decoded.get(ckey))  # cached under its own model
                if msg is None:  # model_validate_json without its Python frame (0.5 us of 1.8 here)
                    msg = model.__pydantic_validator__.validate_json(payload, context=self._context)
                    if len(decoded) >= _DECODED_MAX:
                        decoded.clear()
                    decoded[ckey] = msg
                implausible = self.guard(msg) if self.guard is not None else None
                if implausible is None:
                    return msg
                reason = implausible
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
