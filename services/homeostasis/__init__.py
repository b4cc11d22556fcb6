"""Homeostasis clock service: the robot's internal processes, deficits and well-being."""

from services.homeostasis.service import HomeostasisService

__all__ = ["HomeostasisService"]
