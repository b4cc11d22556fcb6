"""Sensor services: one hardware adapter each, publishing ``sensor/<device>`` readings."""

from services.sensors.service import SensorService

__all__ = ["SensorService"]
