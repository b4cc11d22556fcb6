"""The service-author API: ``from minibus.service import Service, ServiceConfig, Phase, Sub, Pub, QoS``.

A service declares a ``Config``, an optional ``phase``, its subscriptions and
publications, and handlers; it calls ``self.publish`` and reads ``self.config``,
``self.clock``, ``self.log`` and ``self.rng`` (:mod:`minibus.service.base`). What it
declares: :mod:`minibus.service.declare`; how it is configured:
:mod:`minibus.service.config`. docs/services.md is the guide.
"""

from minibus.service.base import Service, ServiceClock, WorkLost
from minibus.service.config import RunOptions, ServiceConfig, ServiceContext, _first_error, derived
from minibus.service.declare import Phase, Pub, QoS, Sub, Topics

__all__ = [
    "Phase",
    "Pub",
    "QoS",
    "RunOptions",
    "Service",
    "ServiceClock",
    "ServiceConfig",
    "ServiceContext",
    "Sub",
    "Topics",
    "WorkLost",
    "_first_error",
    "derived",
]
