"""Action services: one service per action of the processes (sleep, eat, drink, play, ...)."""

from services.actions.service import ActionService

__all__ = ["ActionService"]
