"""The live view: the robot's bus served on a Foxglove WebSocket (``minibus view``).

Each bus key of the chosen topics becomes one Foxglove channel named after the key under
the robot's prefix (``mini/<robot>/dopamine/eat`` → ``/dopamine/eat``), message encoding
``json``, with the JSON Schema of its model (``config/foxglove/minibus-layout.json`` is a
ready layout). Subscribes (FIFO) to ``params.topics`` (names of
:data:`minibus.observe.topics.TOPICS`; default :data:`DEFAULT_TOPICS`) and ``params.keys``
(keys services declare, e.g. ``mood``, with their models from the robot's catalog).
Publishes nothing on the bus; on the WebSocket (foxglove-sdk, ``foxglove.sdk.v1``) a
channel per key, advertised at start for every key it can name (a dopamine channel per
action, each own key without a wildcard) and on the first message of any other.
A message is serialised only when a client watches its channel; a slow client loses its
oldest messages (``params.backlog``). A taken port or a host that does not resolve is a
one-line error at start; an own key no service declares is a ConfigError.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pydantic import Field, field_validator

from minibus.bus import schemas as s
from minibus.bus.keys import Keys
from minibus.errors import ConfigError, UserError
from minibus.observe.topics import TOPICS
from minibus.service import QoS, Service, ServiceConfig, Sub, derived

DEFAULT_TOPICS = ("dopamine", "motivation", "homeostasis", "decision", "expression", "health")
DEFAULT_PORT = 8765


@dataclass(frozen=True)
class ViewSettings:
    """The robot's catalog (built when first asked: the view is built by the catalog too)."""

    catalog: Callable[[], Any]

    def model(self, name: str) -> tuple[str, type[s.Message]]:
        hit = self.catalog().named(name)
        if hit is None:
            raise ConfigError(f"view: no service of the robot declares the key {name!r}")
        return hit


def _lazy(make: Callable[[], Any]) -> Callable[[], Any]:
    made: list[Any] = []
    return lambda: made[0] if made else (made.append(make()) or made[0])


class ViewParams(ServiceConfig):
    host: str = Field("127.0.0.1", description="interface to serve on (loopback unless you mean otherwise)")
    port: int = Field(DEFAULT_PORT, ge=0, le=65535, description="WebSocket port (0: any free port)")
    topics: list[str] = Field(
        default_factory=lambda: list(DEFAULT_TOPICS), description="names of minibus.observe.topics.TOPICS to serve"
    )
    keys: list[str] = Field(
        default_factory=list, description="keys services declare (under mini/<robot>/, e.g. mood) to serve"
    )
    backlog: int = Field(1024, ge=1, description="messages buffered per client before the oldest are dropped")
    catalog: ViewSettings | None = derived(None, "the robot's catalog, built when first asked")

    @field_validator("topics")
    @classmethod
    def _known(cls, topics: list[str]) -> list[str]:
        for name in topics:
            if name not in TOPICS:
                raise ValueError(f"unknown topic {name!r}; known: {', '.join(TOPICS)}")
        return topics

    @classmethod
    def from_spec(cls, spec: Any, params: dict[str, Any]) -> ViewParams:
        config = super().from_spec(spec, params)
        if spec is None:
            return config
        from minibus.observe.catalog import catalog

        return config.model_copy(update={"catalog": ViewSettings(_lazy(lambda: catalog(spec)))})


def json_schema(model: type[s.Message]) -> dict[str, Any]:
    """The JSON Schema Foxglove is given for ``model`` (an object schema titled by its name)."""
    schema = model.model_json_schema(mode="serialization")
    schema.setdefault("type", "object")
    schema["title"] = model.__name__
    return schema


def topic_of(key: str, prefix: str) -> str:
    """The Foxglove topic of a bus key: its path under the robot's prefix, with a leading ``/``."""
    return "/" + key[len(prefix) + 1 :] if key.startswith(prefix + "/") else "/" + key


def known_keys(
    keys: Keys, vocabulary: s.Vocabulary, topics: list[str], own: dict[str, type[s.Message]] | None = None
) -> dict[str, type[s.Message]]:
    """The keys of ``topics`` (and of ``own``, key expression -> model) that can be named
    before any message: every one without a wildcard, and ``dopamine/<action>`` for each
    action of the vocabulary."""
    out: dict[str, type[s.Message]] = {k: m for k, m in (own or {}).items() if "*" not in k}
    for name in topics:
        key, model = TOPICS[name][0](keys), TOPICS[name][1]
        if name == "dopamine":
            out.update({keys.dopamine(a): model for a in sorted(vocabulary.actions)})
        elif "*" not in key:
            out[key] = model
    return out


class FoxgloveView(Service):
    """Serves the chosen topics of the bus on a Foxglove WebSocket (see the module docstring)."""

    Config = ViewParams

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.server = None
        self.context = None
        self.channels: dict[str, Any] = {}
        self.forwarded = 0  # messages handed to the WebSocket server (some client subscribed)

    def own(self) -> dict[str, type[s.Message]]:
        """Key expression -> model of ``params.keys`` (the robot's catalog)."""
        if not self.config.keys:
            return {}
        if self.config.catalog is None:
            raise ConfigError("view: serving services' own keys needs the robot spec")
        return dict(self.config.catalog.model(name) for name in self.config.keys)

    def subscriptions(self) -> list[Sub]:
        named = [(TOPICS[name][0](self.keys), TOPICS[name][1]) for name in self.config.topics]
        return [Sub(key, model, self.on_message, QoS.ACKS) for key, model in [*named, *self.own().items()]]

    async def on_start(self) -> None:
        import foxglove  # here, not at import: the rest of Minibus does not need it

        self.context = foxglove.Context()
        for key, model in known_keys(self.keys, self.ctx.vocabulary, self.config.topics, self.own()).items():
            self._channel(key, model)  # the channels a layout names exist before any message
        try:
            self.server = foxglove.start_server(
                name=f"minibus {self.ctx.robot_id}",
                host=self.config.host,
                port=self.config.port,
                context=self.context,
                message_backlog_size=self.config.backlog,
            )
        except RuntimeError as exc:
            reason = str(exc).removeprefix("FoxgloveError: ")
            raise UserError(f"cannot serve Foxglove on {self.config.host}:{self.config.port}: {reason}") from None
        self.log.info("foxglove_serving", url=self.url)

    async def on_stop(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None
        for channel in self.channels.values():
            channel.close()
        self.channels.clear()

    @property
    def port(self) -> int | None:
        return self.server.port if self.server is not None else None

    @property
    def url(self) -> str:
        return f"ws://{self.config.host}:{self.port}"

    def _channel(self, key: str, model: type[s.Message]):
        import foxglove

        topic = topic_of(key, self.keys.prefix)
        channel = self.channels.get(topic)
        if channel is None:
            channel = self.channels[topic] = foxglove.Channel(
                topic, schema=json_schema(model), context=self.context, metadata={"key": key}
            )
        return channel

    def on_message(self, msg: s.Message, key: str) -> None:
        channel = self.channels.get(topic_of(key, self.keys.prefix)) or self._channel(key, type(msg))
        if channel.has_sinks():
            channel.log(msg.model_dump_json().encode(), log_time=time.time_ns())
            self.forwarded += 1
