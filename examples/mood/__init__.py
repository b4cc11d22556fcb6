"""A new process's service with a message and a key of its own (see service.py)."""

from examples.mood.messages import Mood
from examples.mood.service import MoodService

__all__ = ["Mood", "MoodService"]
