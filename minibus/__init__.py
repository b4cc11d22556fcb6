"""Minibus: a Zenoh runtime for motivated, dopamine-driven social robots."""

__version__ = "0.1.0"
