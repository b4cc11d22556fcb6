"""Delivery between the buses of one process without a round trip through Zenoh.

In a one-process robot (:mod:`minibus.run.inprocess`) every service has its own
:class:`~minibus.bus.Bus` on one shared Zenoh session, and a :class:`LocalHub` shared by
those buses delivers between them. Local subscribers get a message from
:meth:`LocalHub.publish` through their bus's mailbox, in publication order, with the same
hand-over, queue, policies and ``guard`` as a sample from Zenoh; the message is validated
once, on publish, with the robot's vocabulary, and the validated (immutable) object is
shared. An invalid message is a reject of each receiving bus, as over the network.

Remote subscribers (``minibus echo``, ``record``, ``view``) get the same bytes over Zenoh
once (publishers ``allowed_destination=REMOTE``, subscribers ``allowed_origin=REMOTE``).
While a matching listener on ``mini/**`` sees no remote subscriber, nothing is serialised
or put and no per-key publisher is declared. Key matching is Zenoh's
(``KeyExpr.intersects``), cached per key and updated as subscriptions come and go.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import types
import typing
from typing import TYPE_CHECKING, Any

import zenoh
from pydantic import BaseModel

from minibus.bus.keys import ROOT
from minibus.bus.schemas import Message

if TYPE_CHECKING:  # pragma: no cover
    from minibus.bus import Bus, Subscription
    from minibus.bus.mailbox import Mailbox

REMOTE = zenoh.Locality.REMOTE


def _checks_vocabulary(annotation: Any) -> bool:
    """Whether a field's type carries a vocabulary check anywhere inside it."""
    for meta in getattr(annotation, "__metadata__", ()):
        if hasattr(getattr(meta, "func", None), "vocabulary_kind"):
            return True
    return any(_checks_vocabulary(arg) for arg in typing.get_args(annotation))


_SELF_VALID: dict[type[BaseModel], bool] = {}


def self_valid(cls: type[BaseModel]) -> bool:
    """Whether an instance of ``cls`` built by its constructor is exactly what validating
    its JSON would give: no field's check depends on the robot's vocabulary (the
    constructor cannot see it). Such a message published in this process is not validated
    again for its local subscribers (this process builds messages through their
    constructors; ``model_construct`` would bypass the checks)."""
    known = _SELF_VALID.get(cls)
    if known is None:
        known = _SELF_VALID[cls] = not any(
            _checks_vocabulary(f.annotation)
            or any(hasattr(getattr(m, "func", None), "vocabulary_kind") for m in f.metadata)
            for f in cls.model_fields.values()
        )
    return known


def _kinds(metadata: Any) -> list[str]:
    return [m.func.vocabulary_kind for m in metadata if hasattr(getattr(m, "func", None), "vocabulary_kind")]


def _has_model(annotation: Any) -> bool:
    """Whether a nested pydantic model hides in ``annotation`` (its fields are not looked into)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return True
    return any(_has_model(arg) for arg in typing.get_args(annotation))


def _name_kind(annotation: Any) -> str | None:
    """The vocabulary kind of a name type (``Annotated[str, ..., _known(kind)]``) that has no
    other vocabulary check inside, else ``None``."""
    if typing.get_origin(annotation) is not typing.Annotated:
        return None
    kinds = _kinds(annotation.__metadata__)
    if len(kinds) != 1 or _checks_vocabulary(typing.get_args(annotation)[0]):
        return None
    return kinds[0]


_UNSUPPORTED = object()


def _field_kind(info: Any) -> Any:
    """The vocabulary kind that checks a field's names (the field itself, an optional name,
    the items of a list/tuple/set or the keys of a dict), ``None`` when the vocabulary does
    not check it, ``_UNSUPPORTED`` for any other shape."""
    ann = info.annotation
    if _has_model(ann):
        return _UNSUPPORTED
    kinds = _kinds(info.metadata)
    if kinds:  # the whole value: a name, or names (a dict's keys, a list's items)
        return kinds[0] if len(kinds) == 1 and not _checks_vocabulary(ann) else _UNSUPPORTED
    if not _checks_vocabulary(ann):
        return None
    origin, args = typing.get_origin(ann), typing.get_args(ann)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        kind = _name_kind(inner[0]) if len(inner) == 1 else None
    elif origin in (list, tuple, set, frozenset) and args and (len(args) == 1 or args[1:] == (Ellipsis,)):
        kind = _name_kind(args[0])
    elif origin is dict and len(args) == 2 and not _checks_vocabulary(args[1]):
        kind = _name_kind(args[0])
    else:
        kind = None
    return _UNSUPPORTED if kind is None else kind


_NAMES: dict[type[BaseModel], tuple[tuple[str, str], ...] | None] = {}


def vocabulary_fields(cls: type[BaseModel]) -> tuple[tuple[str, str], ...] | None:
    """``(field, vocabulary kind)`` of every field of ``cls`` whose names the vocabulary
    checks, when each is a name, an optional name, or names (list/tuple/set items, dict
    keys) and nothing else of the message depends on the vocabulary; ``()`` for a
    :func:`self_valid` class; ``None`` when some check has another shape (the message's
    JSON is then validated on publish). A message built by its constructor whose names
    are all known is what validating its JSON would give: only the names are left to check."""
    if cls in _NAMES:
        return _NAMES[cls]
    plan: tuple[tuple[str, str], ...] | None = ()
    if not self_valid(cls):
        fields: list[tuple[str, str]] = []
        for name, info in cls.model_fields.items():
            kind = _field_kind(info)
            if kind is _UNSUPPORTED:
                plan = None
                break
            if kind is not None:
                fields.append((name, kind))
        else:
            plan = tuple(fields)
    _NAMES[cls] = plan
    return plan


def names_known(fields: tuple[tuple[str, str], ...], msg: Any, vocabulary: Any) -> bool:
    """Whether every name of ``msg`` in ``fields`` (:func:`vocabulary_fields`) is one the
    vocabulary knows (the same test as the schemas' ``_known``: an empty set checks nothing)."""
    for name, kind in fields:
        known = getattr(vocabulary, kind, None)
        if not known:
            continue
        value = getattr(msg, name)
        if value is None:
            continue
        if isinstance(value, str):
            if value not in known:
                return False
        else:
            for item in value:  # a dict's keys, a list's items
                if item not in known:
                    return False
    return True


class LocalHub:
    """The local subscriptions of the buses sharing one session, and remote interest."""

    DRAIN_BATCH = 4096  #: entries handed over per turn of the loop at most

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        # local deliveries not yet accepted by their mailboxes, in publication order: one
        # loop callback hands over all of them (instead of one per receiving mailbox)
        self._inbox: collections.deque[tuple[Mailbox, Subscription, Any, str]] = collections.deque()
        self._scheduled = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._subs: dict[int, Subscription] = {}  # by id, in the order they were made
        self._routes: dict[str, list[Subscription]] = {}
        self._exprs: dict[int, zenoh.KeyExpr] = {}
        self._member: dict[int, list[str]] = {}  # by subscription: the cached routes it is in
        self._spaces: dict[str, dict[int, Subscription]] = {}  # by robot segment (see _space)
        self.remote = False  #: some subscriber of another session matches ``mini/**``
        self._watch = session.declare_publisher(f"{ROOT}/**", allowed_destination=REMOTE)
        self._listener = self._watch.declare_matching_listener(self._on_matching)
        # zenoh's stub says bool; 1.10 returns a MatchingStatus (as its listener is given)
        self.remote = bool(self._watch.matching_status.matching)  # type: ignore[attr-defined]

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:  # on a Zenoh thread: one attribute write
        self.remote = bool(status.matching)

    # subscriptions
    @staticmethod
    def _space(key: str) -> str:
        """The robot segment of a key (``mini/<robot>/...``), or ``*`` when it has a wildcard
        there (it may match any robot's keys)."""
        parts = key.split("/", 2)
        space = parts[1] if len(parts) > 1 else ""
        return "*" if "*" in space or "$" in space or parts[0] != ROOT else space

    def add(self, sub: Subscription) -> None:
        expr = zenoh.KeyExpr(sub.key)
        self._subs[id(sub)] = sub
        self._exprs[id(sub)] = expr
        self._spaces.setdefault(self._space(sub.key), {})[id(sub)] = sub
        self._member[id(sub)] = member = []
        for key, subs in self._routes.items():  # the newest subscription comes last, as in route()
            if expr.intersects(zenoh.KeyExpr(key)):
                subs.append(sub)
                member.append(key)

    def remove(self, sub: Subscription) -> None:
        if self._subs.pop(id(sub), None) is not None:
            self._exprs.pop(id(sub), None)
            self._spaces.get(self._space(sub.key), {}).pop(id(sub), None)
            for key in self._member.pop(id(sub), ()):
                subs = self._routes.get(key)
                if subs is not None and sub in subs:
                    subs.remove(sub)

    def route(self, key: str) -> list[Subscription]:
        """The local subscriptions a message on ``key`` reaches, in subscription order."""
        subs = self._routes.get(key)
        if subs is None:
            expr = zenoh.KeyExpr(key)
            space = self._space(key)
            # only the subscriptions of the key's robot, and those with a wildcard for the
            # robot, can match: a fleet's first publication on a key does not scan every robot
            if space == "*":
                candidates = self._subs
            else:
                own, wild = self._spaces.get(space, {}), self._spaces.get("*", {})
                candidates = own if not wild else {i: self._subs[i] for i in self._subs if i in own or i in wild}
            subs = self._routes[key] = [s for i, s in candidates.items() if self._exprs[i].intersects(expr)]
            for sub in subs:
                self._member[id(sub)].append(key)
        return subs

    def wants(self, key: str) -> bool:
        """Whether a message on ``key`` would reach anyone (here or on another session)."""
        return self.remote or bool(self.route(key))

    # publishing
    def publish(self, bus: Bus, key: str, msg: Any) -> None:
        """Deliver ``msg`` to the local subscribers of ``key`` and, if anyone outside
        listens, put it on Zenoh; in publication order for each subscriber."""
        subs = self._routes.get(key)
        if subs is None:
            subs = self.route(key)
        cls = type(msg)
        remote = self.remote
        if remote:
            payload = cls.__pydantic_serializer__.to_json(msg)
            bus._put(bus._remote_publisher(key), payload, key)
        else:
            bus._publishers.setdefault(key, None)  # published here (minibus graph); nothing to send
            bus.stats.msgs_out += 1
            if not subs:
                return
            payload = None
        fields = _NAMES[cls] if cls in _NAMES else vocabulary_fields(cls)
        if fields is not None:  # validated when it was built, but for its names
            vocabulary = None
            for sub in subs:
                if sub.model is not cls:
                    break
                if fields and sub.bus.vocabulary is not vocabulary:
                    vocabulary = sub.bus.vocabulary
                    if not names_known(fields, msg, vocabulary):
                        break  # validated as JSON below: the same reject, the same reason
            else:
                self._hand_over(subs, key, msg)
                return
        if payload is None:
            payload = cls.__pydantic_serializer__.to_json(msg)
        self._deliver(subs, key, payload)

    def publish_raw(self, bus: Bus, key: str, payload: bytes) -> None:
        """Raw bytes (tools and tests): put for remote subscribers, and validated by each
        local subscriber's bus like a sample from the network."""
        if self.remote:
            bus._put(_RemotePut(self.session, key), payload, key)
        else:
            bus.stats.msgs_out += 1
        for sub in self.route(key):
            mailbox = sub.bus._mailbox
            if mailbox is not None:
                mailbox.post(sub, payload, key)

    def _hand_over(self, subs: list[Subscription], key: str, msg: Any) -> None:
        for sub in subs:
            mailbox = sub.bus._mailbox
            if mailbox is not None:
                self._inbox.append((mailbox, sub, msg, key))
        self._schedule()

    def _schedule(self) -> None:
        if not self._scheduled and self._inbox:
            self._scheduled = True
            if self._loop is None:
                self._loop = asyncio.get_running_loop()
            self._loop.call_soon(self._drain)

    def _deliver(self, subs: list[Subscription], key: str, payload: bytes) -> None:
        shared: dict[type[Message], Any] = {}  # model -> the message validated once (None: rejected)
        for sub in subs:
            bus, mailbox = sub.bus, sub.bus._mailbox
            model = sub.model
            if mailbox is None or model is None:  # (a local subscription is a message's: it has a model)
                continue
            if model not in shared:
                shared[model] = bus.validate(key, payload, model)
            msg = shared[model]
            if msg is None:  # validate() says why in last_reason
                bus.reject(key, model.__name__, bus.last_reason or "invalid payload")
                continue
            self._inbox.append((mailbox, sub, msg, key))
        self._schedule()

    def _drain(self) -> None:
        # What the handlers publish while the drain runs is handed over in the same turn of
        # the loop, after what was already there (publication order), up to DRAIN_BATCH
        # entries: a phase's chain (tick, handler, its publications, the acknowledgement
        # that sends the next tick) costs one loop iteration, not one per hop. Every entry
        # comes from this loop's own thread, so nothing can flood it from outside.
        inbox = self._inbox
        try:
            for _ in range(self.DRAIN_BATCH):
                if not inbox:
                    break
                mailbox, sub, msg, key = inbox.popleft()
                mailbox._accept(sub, msg, key, True)
        finally:
            self._scheduled = False
            if inbox:  # the batch is used up: the rest after whatever else is ready
                self._schedule()

    def pending(self) -> int:
        """Local deliveries not yet handed to their mailboxes."""
        return len(self._inbox)

    def close(self) -> None:
        with contextlib.suppress(Exception):  # gone with the session
            self._listener.undeclare()
        with contextlib.suppress(Exception):
            self._watch.undeclare()
        self._subs.clear()
        self._routes.clear()
        self._member.clear()
        self._spaces.clear()
        self._inbox.clear()


class _RemotePut:
    __slots__ = ("session", "key")

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.session, self.key = session, key

    def put(self, payload: bytes | str) -> None:
        self.session.put(self.key, payload, allowed_destination=REMOTE)
