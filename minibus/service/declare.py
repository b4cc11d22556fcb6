"""What a service declares: its phase of the step, what it hears and what it says.

:class:`Phase` orders the phases of one step (the numbers travel in ticks and
acknowledgements). :class:`Sub` is one subscription (key, message model, handler, a
:class:`QoS` preset, optionally rate-limited at the edge); :class:`Pub` one publication
(key, message model); :class:`Topics` every key a built service uses, from which the ACL
and ``minibus graph`` are derived. No I/O.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import IntEnum
from typing import Any, ClassVar

from minibus.bus import Policy
from minibus.bus.schemas import Message


class Phase(IntEnum):
    """When in a step the clock ticks a service (``Service.phase``), in order.

    The numbers travel in ticks and acknowledgements (``clock/tick/<phase>``); a phase
    is ticked only when some service works in it. A service whose step ends on a
    message rather than on its tick (the arbiter on the step's motivation, the actions on
    the step's decision) works in the phase of the service that sends that message and
    marks that subscription :attr:`QoS.STEP`: one phase holds the chain. EXPRESS is the
    step's output: ticked last, never waited for (what is expressed never feeds back)."""

    WORLD = 0  #: the simulated world and user act (mock side only)
    SENSE = 1  #: hardware adapters publish their readings
    PERCEIVE = 2  #: perception, user profiles, homeostasis (independent of what is perceived now)
    VALUE = 4  #: the dopamine engine, then, chained on its motivation, the arbiter and the actions
    EXPRESS = 7  #: expression and idle-motion managers drive the actuators (not waited for)


@dataclass(frozen=True)
class QoS:
    """How a subscription's messages are queued and admitted: use a preset.

    ``SENSOR``/``STATE``: only the newest pending message counts (latest wins);
    ``COMMANDS``: every message, in order (commands, events, statuses; the default);
    ``ACKS``: every message in order, a deep queue (acknowledgements, observers);
    ``STEP``: every message in order, and the one of the current step ends this
    service's step (see :class:`Phase`): the base refuses one of a step not ticked yet,
    calls :meth:`Service.on_repeat` for one already done, else the handler, then
    acknowledges. A message with ``preview=True`` never ends a step.
    ``preset.limited(rate)``: at most ``trust.<rate>_rate`` messages a second per
    ``source``, the rest rejected, at the edge (``"stimulus"``, ``"feedback"``,
    ``"preview"``); a step's own message (``preview=False``) and the service's own
    (``source`` is its name) are never limited."""

    policy: Policy = Policy.FIFO
    depth: int | None = None
    ends_step: bool = False
    rate: str | None = None

    def limited(self, rate: str) -> QoS:
        return replace(self, rate=rate)

    SENSOR: ClassVar[QoS]
    STATE: ClassVar[QoS]
    COMMANDS: ClassVar[QoS]
    ACKS: ClassVar[QoS]
    STEP: ClassVar[QoS]


QoS.SENSOR = QoS(Policy.LATEST)
QoS.STATE = QoS(Policy.LATEST)
QoS.COMMANDS = QoS(Policy.FIFO)
QoS.ACKS = QoS(Policy.FIFO, depth=100_000)
QoS.STEP = QoS(Policy.FIFO, ends_step=True)


@dataclass(frozen=True)
class Sub:
    """A subscription (:meth:`Service.subscriptions`): ``handler(msg)`` for each valid
    ``model`` on ``key``, or ``handler(msg, key)`` when it has a parameter named ``key``."""

    key: str
    model: type[Message]
    handler: Callable[..., Any]
    qos: QoS = QoS.COMMANDS


@dataclass(frozen=True)
class Pub:
    """A publication (:meth:`Service.publications`): ``model`` messages on ``key`` (a key
    expression). The security ACL and ``minibus graph`` are derived from these."""

    key: str
    model: type[Message]


@dataclass(frozen=True)
class Topics:
    """The key expressions one service uses, by what it does on them (see :meth:`Service.topics`)."""

    publishes: tuple[str, ...]
    subscribes: tuple[str, ...]
    queryables: tuple[str, ...]
    tokens: tuple[str, ...]
