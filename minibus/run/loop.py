"""The event loop of every minibus process: uvloop where it is installed, else asyncio's own.

:func:`run` runs a coroutine on that loop; :func:`kind` says which loop it will be.
uvloop (libuv) does the wake-up of each hop of a step in C; it is a dependency on Linux
and macOS, and elsewhere (Windows) asyncio's loop runs. The whole robot in one process
(``--in-process``) runs on it too, so every process runs the loop the tests run on.

``MINIBUS_LOOP=asyncio`` picks asyncio's loop anyway (its debug mode, tools that patch its
internals); ``MINIBUS_LOOP=uvloop`` insists on uvloop and is a
:class:`minibus.errors.UserError` where it is missing, as is any other value. The choice
is made per process, each time :func:`run` is called; children inherit the variable.
"""

from __future__ import annotations

import asyncio
import os
from collections.abc import Coroutine
from typing import Any, Literal, TypeVar

from minibus.errors import UserError

T = TypeVar("T")
ENV = "MINIBUS_LOOP"
CHOICES = ("uvloop", "asyncio")


def kind() -> Literal["uvloop", "asyncio"]:
    """The loop :func:`run` runs in this process (``MINIBUS_LOOP``, else uvloop if it imports)."""
    wanted = os.environ.get(ENV, "").strip().lower()
    if wanted and wanted not in CHOICES:
        raise UserError(f"{ENV}={os.environ[ENV]!r}: choose one of {', '.join(CHOICES)} (or leave it unset)")
    if wanted == "asyncio":
        return "asyncio"
    try:
        import uvloop  # noqa: F401
    except ImportError:
        if wanted == "uvloop":
            raise UserError(f"{ENV}=uvloop but uvloop is not installed (pip install uvloop)") from None
        return "asyncio"
    return "uvloop"


def run(main: Coroutine[Any, Any, T]) -> T:
    """``asyncio.run(main)`` on the loop :func:`kind` names."""
    try:
        which = kind()
    except UserError:
        main.close()  # never started: no "coroutine was never awaited"
        raise
    if which == "uvloop":
        import uvloop

        return uvloop.run(main)
    return asyncio.run(main)
