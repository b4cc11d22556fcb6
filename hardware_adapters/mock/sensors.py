"""The mock sensor: readings come from ``inject`` (the SensorService forwards ``mock/<kind>``)
or from a scenario in its params, a list of ``[t, reading]`` pairs, injected on the
first poll at or after ``t``::

    adapter_params: {scenario: [[0, {level: 0.9}], [30, {level: 0.05}], [90, {level: 0.8}]]}
"""

from __future__ import annotations

import collections
from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from hardware_adapters.base import ChangeFilter, Recent, SensorAdapter
from minibus.bus.schemas import Message
from minibus.errors import ConfigError, format_validation_error


class MockParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    scenario: list[tuple[float, dict[str, Any]]] = Field(
        default_factory=list, description="[t, reading fields] pairs, injected when a poll reaches t"
    )


class MockSensor(SensorAdapter):
    """A sensor whose readings are told to it.

    Level-like devices (``every_reading = False``) report the newest injected reading if
    it differs from the last one reported; touch (``every_reading = True``) reports every
    injected reading, one per poll, in order (the last 1,024 not yet polled). ``injected``
    keeps the last 256 readings it was told.
    """

    Params = MockParams
    every_reading: ClassVar[bool] = False

    def __init__(self, params: dict[str, Any] | None = None, *, log=None) -> None:
        super().__init__(params, log=log)
        try:
            self.scenario = sorted(
                ((float(t), self.model.model_validate(r)) for t, r in self.params.scenario), key=lambda row: row[0]
            )
        except ValidationError as exc:
            raise ConfigError(
                f"{type(self).__name__}: invalid scenario reading: {format_validation_error(exc, first=True)}"
            ) from None
        self._next = 0  # index of the next scenario entry
        self._pending: collections.deque[Message] = collections.deque(maxlen=1024)  # unpolled: the newest
        self._filter = ChangeFilter()
        self.injected: Recent = Recent()

    def inject(self, reading: Message) -> None:
        """Tell the sensor to produce ``reading`` (a ``model`` instance)."""
        if not isinstance(reading, self.model):
            raise TypeError(f"{type(self).__name__} reads {self.model.__name__}, not {type(reading).__name__}")
        self.injected.append(reading)
        if not self.every_reading:
            self._pending.clear()
        self._pending.append(reading)

    def poll(self, t: float) -> Message | None:
        while self._next < len(self.scenario) and self.scenario[self._next][0] <= t:
            self.inject(self.scenario[self._next][1])
            self._next += 1
        while self._pending:
            reading = self._pending.popleft()
            if self.every_reading or self._filter.changed(reading):
                return reading.model_copy(update={"t": float(t)})
        return None
