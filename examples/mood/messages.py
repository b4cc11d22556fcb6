"""The mood service's own message: it lives in this package, not in ``minibus/``."""

from __future__ import annotations

from pydantic import Field

from minibus.bus.schemas import Message


class Mood(Message):
    """How the robot feels after a step's decision."""

    step: int = Field(ge=0)
    t: float = Field(ge=0)
    valence: float = Field(ge=-1.0, le=1.0, description="-1 miserable .. 1 content")
    action: str | None = Field(None, description="the action decided in this step")
