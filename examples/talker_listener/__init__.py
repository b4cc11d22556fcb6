"""A talker and a listener with a message and a key of their own (see service.py)."""

from examples.talker_listener.messages import Chat
from examples.talker_listener.service import Listener, Talker

__all__ = ["Chat", "Listener", "Talker"]
