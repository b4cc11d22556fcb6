"""Dopamine engine service: the model of docs/model.md §2-6, learning online."""

from services.dopamine.service import DopamineService

__all__ = ["DopamineService"]
