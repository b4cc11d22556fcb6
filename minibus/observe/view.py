"""The live view: the robot's bus served on a Foxglove WebSocket (``minibus view``).

Purpose
    Lets Foxglove (desktop or web app: *Open connection* → *Foxglove WebSocket* →
    ``ws://127.0.0.1:8765``) show the robot live. Each bus key of the chosen topics becomes
    one Foxglove channel named after the key under the robot's prefix
    (``mini/<robot>/dopamine/eat`` → ``/dopamine/eat``), with message encoding ``json``
    and the JSON Schema of the key's pydantic model, so Foxglove shows fields by name.
    ``config/foxglove/minibus-layout.json`` is a ready layout for these channels.
Subscribes
    The keys of ``params.topics`` (names of :data:`minibus.observe.topics.TOPICS`; default
    :data:`DEFAULT_TOPICS`: dopamine per action, motivation, homeostasis (deficits and
    well-being), decisions, expressions and health), FIFO.
Publishes
    Nothing on the bus. On the WebSocket (foxglove-sdk's server, subprotocol
    ``foxglove.sdk.v1``): one channel per key, advertised at start for every key it can
    name from the config (a dopamine channel per action) and on the first message of any
    other key (e.g. each service's ``/health/<service>``); a message's log time is the
    wall time it was received.
State
    The channels; nothing else. A message is serialised only when some client is
    subscribed to its channel, so an unwatched view costs one validation per message.
Failure
    A port that is taken or a host that does not resolve is a one-line error at start.
    A slow client loses its oldest messages (the server's per-client backlog,
    ``params.backlog``): the view never holds the bus up.
"""

from __future__ import annotations

import time
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

from minibus.bus import schemas as s
from minibus.bus import Policy
from minibus.errors import UserError
from minibus.bus.keys import Keys
from minibus.service import Service, Sub
from minibus.observe.topics import TOPICS

DEFAULT_TOPICS = ("dopamine", "motivation", "homeostasis", "decision", "expression", "health")
DEFAULT_PORT = 8765


class ViewParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    host: str = Field("127.0.0.1", description="interface to serve on (loopback unless you mean otherwise)")
    port: int = Field(DEFAULT_PORT, ge=0, le=65535, description="WebSocket port (0: any free port)")
    topics: list[str] = Field(default_factory=lambda: list(DEFAULT_TOPICS),
                              description="names of minibus.observe.topics.TOPICS to serve")
    backlog: int = Field(1024, ge=1, description="messages buffered per client before the oldest are dropped")

    @field_validator("topics")
    @classmethod
    def _known(cls, topics: list[str]) -> list[str]:
        for name in topics:
            if name not in TOPICS:
                raise ValueError(f"unknown topic {name!r}; known: {', '.join(TOPICS)}")
        return topics


def json_schema(model: type[s.Message]) -> dict[str, Any]:
    """The JSON Schema Foxglove is given for ``model`` (an object schema titled by its name)."""
    schema = model.model_json_schema(mode="serialization")
    schema.setdefault("type", "object")
    schema["title"] = model.__name__
    return schema


def topic_of(key: str, prefix: str) -> str:
    """The Foxglove topic of a bus key: its path under the robot's prefix, with a leading ``/``."""
    return "/" + key[len(prefix) + 1:] if key.startswith(prefix + "/") else "/" + key


def known_keys(keys: Keys, vocabulary: s.Vocabulary, topics: list[str]) -> dict[str, type[s.Message]]:
    """The keys of ``topics`` that can be named before any message: every topic without a
    wildcard, and ``dopamine/<action>`` for each action of the vocabulary."""
    out: dict[str, type[s.Message]] = {}
    for name in topics:
        key, model = TOPICS[name][0](keys), TOPICS[name][1]
        if name == "dopamine":
            out.update({keys.dopamine(a): model for a in sorted(vocabulary.actions)})
        elif "*" not in key:
            out[key] = model
    return out


class FoxgloveView(Service):
    """Serves the chosen topics of the bus on a Foxglove WebSocket (see the module docstring)."""

    Params = ViewParams

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.server = None
        self.context = None
        self.channels: dict[str, Any] = {}
        self.forwarded = 0  # messages handed to the WebSocket server (some client subscribed)

    def subscriptions(self) -> list[Sub]:
        return [Sub(TOPICS[name][0](self.keys), TOPICS[name][1], self.on_message, Policy.FIFO,
                    maxsize=100_000, with_key=True) for name in self.params.topics]

    async def on_start(self) -> None:
        import foxglove  # here, not at import: the rest of Minibus does not need it

        self.context = foxglove.Context()
        for key, model in known_keys(self.keys, self.ctx.vocabulary, self.params.topics).items():
            self._channel(key, model)  # the channels a layout names exist before any message
        try:
            self.server = foxglove.start_server(
                name=f"minibus {self.ctx.robot_id}", host=self.params.host, port=self.params.port,
                context=self.context, message_backlog_size=self.params.backlog)
        except RuntimeError as exc:
            reason = str(exc).removeprefix("FoxgloveError: ")
            raise UserError(f"cannot serve Foxglove on {self.params.host}:{self.params.port}: {reason}") from None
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
        return f"ws://{self.params.host}:{self.port}"

    def _channel(self, key: str, model: type[s.Message]):
        import foxglove

        topic = topic_of(key, self.keys.prefix)
        channel = self.channels.get(topic)
        if channel is None:
            channel = self.channels[topic] = foxglove.Channel(
                topic, schema=json_schema(model), context=self.context, metadata={"key": key})
        return channel

    def on_message(self, msg: s.Message, key: str) -> None:
        channel = self.channels.get(topic_of(key, self.keys.prefix)) or self._channel(key, type(msg))
        if channel.has_sinks():
            channel.log(msg.model_dump_json().encode(), log_time=time.time_ns())
            self.forwarded += 1
