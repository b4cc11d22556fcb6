"""Liveliness manager: spontaneous blinking and breathing by state."""

from .policy import Liveliness, LivelinessSettings, breathing_rate
from .service import LivelinessManager

__all__ = ["Liveliness", "LivelinessManager", "LivelinessSettings", "breathing_rate"]
