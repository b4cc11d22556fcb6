"""The replay input service: a recording's inputs, step by step, in place of the world."""

from services.replay.service import ReplayInputs

__all__ = ["ReplayInputs"]
