"""Two tiny services that talk over the bus: the demo and a test fixture.

``Talker`` publishes an ``Expression`` named ``word`` on every tick; ``Listener`` counts
what it hears and logs every ``log_every``-th message. Both work in phase WORLD, so
``minibus up --config config/demo.yaml --sim --steps 20`` runs lock-stepped. ``Crasher``
dies ``after`` seconds after it starts (the supervisor's restart policy under test).
"""

from __future__ import annotations

from minibus.bus.schemas import Expression, Tick
from minibus.service import Phase, Pub, Service, ServiceConfig, Sub


class Talker(Service):
    """Says ``word`` every tick. Publishes: ``expression``."""

    class Config(ServiceConfig):
        word: str = "hello"

    phase = Phase.WORLD

    def publications(self) -> list[Pub]:
        return [Pub(self.keys.expression(), Expression)]

    def on_tick(self, tick: Tick) -> None:
        self.publish(
            self.keys.expression(),
            Expression(name=self.config.word, source=self.name, t=tick.t, params={"step": tick.step}),
        )


class Listener(Service):
    """Counts the expressions it hears. Subscribes: ``expression``."""

    class Config(ServiceConfig):
        log_every: int = 1

    phase = Phase.WORLD  # stepped with the talker: a lock-stepped run ends after it heard the last

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.heard = 0

    def subscriptions(self) -> list[Sub]:
        return [Sub(self.keys.expression(), Expression, self.on_expression)]

    def on_expression(self, msg: Expression) -> None:
        self.heard += 1
        if self.heard % self.config.log_every == 0:
            self.log.info("heard", word=msg.name, source=msg.source, step=msg.params.get("step"), total=self.heard)


class Crasher(Service):
    """A service that dies ``after`` seconds after it starts: exercises the restart policy."""

    class Config(ServiceConfig):
        after: float = 0.2

    async def on_start(self) -> None:
        import asyncio
        import os

        asyncio.get_running_loop().call_later(self.config.after, os._exit, 1)
