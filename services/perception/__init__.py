"""Perception manager service: raw sensor readings to stimuli, touch to signed feedback."""

from services.perception.service import PerceptionService

__all__ = ["PerceptionService"]
