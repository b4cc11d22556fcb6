"""Two tiny services that talk over the bus: the foundation's demo and test fixture.

``Talker`` publishes an ``Expression`` named ``hello`` on every tick; ``Listener`` counts
what it hears and logs every ``log_every``-th message. Both are stepped, so
``minibus up --config config/demo.yaml --sim --steps 20`` runs lock-stepped.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

from minibus.bus.schemas import Expression, Tick
from minibus.service import Service, Sub


class TalkerParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    word: str = "hello"


class Talker(Service):
    """Purpose: says ``word`` every tick. Publishes: ``expression``. Subscribes: ticks."""

    Params = TalkerParams
    stepped = True

    def publications(self) -> list[str]:
        return [self.keys.expression()]

    def on_tick(self, tick: Tick) -> None:
        self.publish(self.keys.expression(),
                     Expression(name=self.params.word, source=self.name, t=tick.t, params={"step": tick.step}))


class ListenerParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    log_every: int = 1


class Listener(Service):
    """Purpose: counts the expressions it hears. Subscribes: ``expression``, ticks."""

    Params = ListenerParams
    stepped = True

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.heard = 0

    def subscriptions(self) -> list[Sub]:
        return [Sub(self.keys.expression(), Expression, self.on_expression)]

    def on_expression(self, msg: Expression) -> None:
        self.heard += 1
        if self.heard % self.params.log_every == 0:
            self.log.info("heard", word=msg.name, source=msg.source, step=msg.params.get("step"), total=self.heard)

    def on_tick(self, tick: Tick) -> None:
        pass


class CrasherParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    after: float = 0.2


class Crasher(Service):
    """A service that dies ``after`` seconds after it starts: exercises the restart policy."""

    Params = CrasherParams

    async def on_start(self) -> None:
        import asyncio
        import os

        asyncio.get_running_loop().call_later(self.params.after, os._exit, 1)
