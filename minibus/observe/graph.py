"""Who publishes and subscribes what: the data behind ``minibus graph``.

Every service answers a query on ``topics/<service>`` with a
:class:`~minibus.bus.schemas.ServiceTopics`: the key expressions it subscribes to (read from
its bus, so always exact), the keys it has published on so far (idem), and the keys its
class *declares* it publishes (:meth:`Service.topics`, which the security ACL is
derived from too) (a key it publishes only
now and then, such as a stimulus onset, shows before it first happens). ``minibus
graph`` joins those answers with the liveliness tokens and matches publications to
subscriptions by key-expression intersection (:func:`intersects`).

Pure logic apart from :func:`describe`, which reads a running service's bus.
"""

from __future__ import annotations

from typing import Any

from minibus.bus.schemas import ServiceTopics


def class_path(cls: type) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def declared(service) -> list[str]:
    """The keys (relative) a service declares it publishes: its class's
    :meth:`~minibus.service.Service.topics` (the same declarations the security ACL is
    derived from), health and clock acknowledgements included."""
    keys = service.keys  # topics().publishes: the key expression of each Pub
    return [keys.relative(k) for k in service.topics().publishes]


def describe(service) -> ServiceTopics:
    """The :class:`ServiceTopics` of a started service, from its bus and its class."""
    bus, keys = service.bus, service.keys
    subs = sorted({keys.relative(s.key) for s in list(bus._subs) if s.kind == "message"})
    published = sorted({keys.relative(k) for k in list(bus._publishers)})
    return ServiceTopics(
        service=service.name,
        cls=class_path(type(service)),
        subscribes=subs,
        declared=declared(service),
        published=published,
    )


# -- matching ---------------------------------------------------------------------------


def intersects(a: str, b: str) -> bool:
    """Whether two key expressions (chunks, ``*`` = one chunk, ``**`` = any number) share a key."""
    return _match(tuple(a.split("/")), tuple(b.split("/")))


def _match(a: tuple[str, ...], b: tuple[str, ...]) -> bool:
    if not a or not b:
        return all(x == "**" for x in a + b)
    if a[0] == "**":
        return _match(a[1:], b) or _match(a, b[1:])
    if b[0] == "**":
        return _match(a, b[1:]) or _match(a[1:], b)
    if a[0] == "*" or b[0] == "*" or a[0] == b[0]:
        return _match(a[1:], b[1:])
    return False


def covered(key: str, patterns: list[str]) -> bool:
    """Whether the concrete ``key`` is one of the keys some pattern names."""
    return any(_match(tuple(key.split("/")), tuple(p.split("/"))) for p in patterns)


def publications(t: ServiceTopics) -> list[str]:
    """What ``t``'s service publishes: its declared keys, and every key it was seen
    publishing on that no declared pattern covers."""
    return sorted(set(t.declared) | {k for k in t.published if not covered(k, t.declared)})


HIDDEN = ("health/*", "clock/ack/*")  # every service's heartbeat, every stepped one's acks: shown with --all


def build(alive: list[str], topics: list[ServiceTopics], show_all: bool = False) -> dict[str, Any]:
    """The graph as JSON-ready data: ``services`` (one row each, alive or answering; its
    ``undeclared`` keys are those it was seen publishing that its class does not
    declare) and ``topics`` (each published key with its publishers and the subscribers whose key
    expressions intersect it)."""
    by_name = {t.service: t for t in topics}
    visible = (lambda k: True) if show_all else (lambda k: not any(intersects(k, h) for h in HIDDEN))
    services = []
    for name in sorted(set(alive) | set(by_name)):
        t = by_name.get(name)
        services.append(
            {
                "service": name,
                "alive": name in alive,
                "class": t.cls if t else None,
                "publishes": [k for k in publications(t) if visible(k)] if t else None,
                "subscribes": [k for k in t.subscribes if visible(k)] if t else None,
                "undeclared": [k for k in t.published if not covered(k, t.declared)] if t else None,
            }
        )
    rows: dict[str, dict[str, list[str]]] = {}
    for t in topics:
        for key in publications(t):
            if visible(key):
                rows.setdefault(key, {"publishers": [], "subscribers": []})["publishers"].append(t.service)
    for key, row in rows.items():
        row["subscribers"] = sorted(t.service for t in topics if any(intersects(key, s) for s in t.subscribes))
        row["publishers"].sort()
    return {"services": services, "topics": [{"key": k, **rows[k]} for k in sorted(rows)]}
