"""A talker and a listener on a key of their own, ``chat`` (``self.keys.key("chat")``).

``Talker`` says ``Chat(text=word)`` on its tick of phase WORLD, each step; ``Listener``
hears every ``Chat`` in order (``QoS.COMMANDS``), counts it and logs ``heard``. Both work
in phase WORLD, so the lock-stepped clock waits for both and a ``--sim`` run ends only
once the last step was heard. Run it: ``minibus up --sim --steps 10 --config
examples/talker_listener/robot.yaml`` (from the repository root).
"""

from __future__ import annotations

from examples.talker_listener.messages import Chat
from minibus.bus.schemas import Tick
from minibus.service import Phase, Pub, QoS, Service, ServiceConfig, Sub


class Talker(Service):
    """Says ``word`` every step. Publishes ``chat``."""

    class Config(ServiceConfig):
        word: str = "hello"

    phase = Phase.WORLD

    def publications(self) -> list[Pub]:
        return [Pub(self.keys.key("chat"), Chat)]

    def on_tick(self, tick: Tick) -> None:
        self.publish(self.keys.key("chat"), Chat(step=tick.step, t=tick.t, text=self.config.word))


class Listener(Service):
    """Counts and logs what the talker says. Subscribes ``chat``."""

    phase = Phase.WORLD  # stepped beside the talker: no step ends before the listener's

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.heard: list[Chat] = []

    def subscriptions(self) -> list[Sub]:
        return [Sub(self.keys.key("chat"), Chat, self.on_chat, QoS.COMMANDS)]

    def on_chat(self, msg: Chat) -> None:
        self.heard.append(msg)
        self.log.info("heard", text=msg.text, step=msg.step, total=len(self.heard))
