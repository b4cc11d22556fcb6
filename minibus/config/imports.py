"""Loading the classes a config names as ``"package.module:ClassName"``."""

from __future__ import annotations

import importlib
from typing import TypeVar

from minibus.errors import ConfigError

T = TypeVar("T")


def load_class(path: str, base: type[T], what: str) -> type[T]:
    """Import ``path`` and check it is a subclass of ``base``; any problem is a
    :class:`ConfigError` naming ``what`` (e.g. "service class", "adapter")."""
    module_name, sep, attr = path.partition(":")
    if not sep or not module_name or not attr:
        raise ConfigError(f"{what} {path!r} is not of the form package.module:ClassName")
    try:
        cls = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"cannot load {what} {path!r}: {exc}") from None
    except SyntaxError as exc:  # the user's module does not parse: where, in one line
        raise ConfigError(f"cannot load {what} {path!r}: {exc.msg} ({exc.filename}, line {exc.lineno})") from None
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise ConfigError(f"{what} {path!r} is not a subclass of {base.__name__}")
    return cls
