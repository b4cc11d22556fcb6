"""The bus: Zenoh sessions and the typed, validated publish/subscribe API of services.

``from minibus.bus import Bus, BusSettings, Policy, open_session`` is what a tool or test
needs; the modules hold the parts: :mod:`~minibus.bus.session` (sessions from config),
:mod:`~minibus.bus.bus` (:class:`Bus`), :mod:`~minibus.bus.mailbox` (the hand-over into
the loop), :mod:`~minibus.bus.sender` (publishing off the loop), :mod:`~minibus.bus.local`
(delivery inside one process), :mod:`~minibus.bus.stream`, :mod:`~minibus.bus.keys`,
:mod:`~minibus.bus.schemas` and :mod:`~minibus.bus.trust` (what every message must be).
"""

from minibus.bus.bus import Bus
from minibus.bus.mailbox import BusStats, Mailbox, Policy, Subscription
from minibus.bus.sender import Sender
from minibus.bus.session import DEFAULT_ENDPOINT, BusSettings, open_session, zenoh_config

__all__ = [
    "Bus",
    "BusSettings",
    "BusStats",
    "DEFAULT_ENDPOINT",
    "Mailbox",
    "Policy",
    "Sender",
    "Subscription",
    "open_session",
    "zenoh_config",
]
