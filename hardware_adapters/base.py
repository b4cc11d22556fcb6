"""The hardware adapter interface: one per device kind, mock or real behind it.

A *sensor adapter* turns a device into readings (the reading models of
:data:`minibus.config.devices.BUILTIN_KINDS`); an *actuator adapter* drives a device with
:class:`~minibus.bus.schemas.ActuatorCommand` messages. Services own the bus, adapters own
the device: an adapter never imports the bus, so it is tested with plain files. The
lifecycle (configure, ``open``, ``poll``/``apply``, ``close``) is in :class:`Adapter`.

``poll(t)`` returns one reading stamped ``t``, or ``None`` when nothing changed (level-like
devices report a reading that differs from the last one; touch every new touch; callers
poll again until ``None``). A missing device at ``open()`` is a ``ConfigError`` naming the
path; a reading that fails later (device gone, garbage) is never an exception: the
adapter logs once when the device starts failing (and ``device_recovered``), counts it in
``failures`` and returns ``None``. Methods are synchronous and non-blocking (every device
here is a file); an adapter that must wait may define them ``async``.
"""

from __future__ import annotations

import inspect
from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, ValidationError

from minibus.bus.schemas import ActuatorCommand, Message
from minibus.config.devices import BUILTIN_KINDS
from minibus.config.imports import load_class
from minibus.errors import ConfigError, format_validation_error
from minibus.log import get_logger


class NoParams(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Adapter:
    """Shared configuration, logging and failure reporting of every adapter.

    Lifecycle, the same for sensor and actuator adapters::

        Adapter(params, log=...)   configure only: validate ``params`` (its ``Params`` model), no I/O
        open()                     acquire the device; a missing device is a ConfigError naming the path
        poll(t) / apply(command)   many times
        close()                    release the device; safe to call twice, and after a failed open()
    """

    Params: ClassVar[type[BaseModel]] = NoParams
    kind: ClassVar[str] = ""  #: the device kind (minibus.config.devices); "": a generic adapter, told its kind

    def __init__(self, params: dict[str, Any] | None = None, *, log=None) -> None:
        try:
            self.params = self.Params.model_validate(params or {})
        except ValidationError as exc:
            raise ConfigError(
                f"{type(self).__name__}: invalid adapter_params: {format_validation_error(exc, first=True)}"
            ) from None
        self.log = (log or get_logger()).bind(adapter=type(self).__name__, device=self.kind)
        self.failures = 0  #: readings or writes that failed since the adapter was created
        self._failing: str | None = None

    def open(self) -> None:
        """Acquire the device (no-op by default)."""

    def close(self) -> None:
        """Release the device (no-op by default)."""

    # -- failure reporting -----------------------------------------------------------------
    def failed(self, event: str, **fields: Any) -> None:
        """Count a failure; log ``event`` (a warning) when it is not the failure already logged."""
        self.failures += 1
        what = f"{event}:{fields.get('reason', '')}"
        if what != self._failing:
            self._failing = what
            self.log.warning(event, failures=self.failures, **fields)

    def ok(self) -> None:
        """The device works (again): log ``device_recovered`` after a failure."""
        if self._failing is not None:
            self._failing = None
            self.log.info("device_recovered", failures=self.failures)


class SensorAdapter(Adapter):
    """A device that produces readings of one model (``model``)."""

    model: ClassVar[type[Message]]

    def __init_subclass__(cls, **kw: Any) -> None:
        super().__init_subclass__(**kw)
        kind = BUILTIN_KINDS.get(cls.kind) if cls.kind else None
        if kind is not None and kind.role == "sensor" and "model" not in cls.__dict__:
            cls.model = kind.reading

    def poll(self, t: float) -> Message | None:
        """The reading if it changed since the last poll (touch: the next new touch), else ``None``."""
        raise NotImplementedError


class ChangeFilter:
    """Remembers the last reading reported; ``changed(r)`` if ``r`` differs (``t`` ignored)."""

    def __init__(self) -> None:
        self.last: dict[str, Any] | None = None

    def changed(self, reading: Message) -> bool:
        value = reading.model_dump(exclude={"t", "v"})
        if value == self.last:
            return False
        self.last = value
        return True


class Recent(list):
    """A list that keeps only its last ``maxlen`` items (a robot runs for days: a record
    of every command or reading would grow without bound)."""

    def __init__(self, maxlen: int = 256) -> None:
        super().__init__()
        self.maxlen = maxlen
        self.total = 0  #: items ever appended

    def append(self, item: Any) -> None:
        super().append(item)
        self.total += 1
        if len(self) > self.maxlen:
            del self[: len(self) - self.maxlen]


class ActuatorAdapter(Adapter):
    """A device driven by :class:`ActuatorCommand`; ``history`` records the last 256
    commands applied (``history.total``: how many ever)."""

    def __init__(self, params: dict[str, Any] | None = None, *, log=None) -> None:
        super().__init__(params, log=log)
        self.history: Recent = Recent()

    def apply(self, command: ActuatorCommand) -> None:
        """Drive the device; record ``command`` in ``history`` (also when the device failed)."""
        raise NotImplementedError


def load_adapter(
    path: str, base: type[Adapter], params: dict[str, Any] | None = None, *, log=None, kind=None
) -> Adapter:
    """Import ``"package.module:Class"``, check it is a ``base`` and build it with ``params``.

    A generic sensor adapter (no ``kind`` of its own, e.g. the mock sensor a config's
    ``devices:`` kind uses) is specialised to ``kind`` (a :class:`minibus.config.devices.DeviceKind`)
    and its reading model first."""
    cls = load_class(path, base, "adapter")
    if kind is not None and not cls.kind and issubclass(cls, SensorAdapter):
        cls = type(
            cls.__name__,
            (cls,),
            {
                "kind": kind.name,
                "model": kind.reading,
                "every_reading": kind.every_reading,
                "__module__": cls.__module__,
            },
        )
    return cls(params, log=log)


async def call(fn, *args: Any) -> Any:
    """Call an adapter method, awaiting the result if the adapter made it ``async``."""
    result = fn(*args)
    return await result if inspect.isawaitable(result) else result


async def open_or_missing(adapter: Adapter, *, degraded: bool) -> str | None:
    """Open ``adapter``. A device that does not open (a :class:`ConfigError`) is raised,
    or, under ``minibus up --degraded``, returned as the reason: its service runs on
    without it. ``None``: the device is open."""
    try:
        await call(adapter.open)
    except ConfigError as exc:
        if not degraded:
            raise
        return str(exc)
    return None
