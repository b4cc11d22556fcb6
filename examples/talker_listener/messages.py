"""The talker's own message: it lives here, beside the services, not in ``minibus/``."""

from __future__ import annotations

from pydantic import Field

from minibus.bus.schemas import Message


class Chat(Message):
    """One line the talker says in a step."""

    step: int = Field(ge=0)
    t: float = Field(ge=0)
    text: str = Field(max_length=200)
