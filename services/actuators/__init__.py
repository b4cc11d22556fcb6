"""Actuator services: one hardware adapter each, driven by ``actuator/<kind>`` commands."""

from services.actuators.service import ActuatorService

__all__ = ["ActuatorService"]
