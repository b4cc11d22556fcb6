"""The event loop of every minibus process: uvloop where it is installed, else asyncio's own.

A lock-stepped step of the multi-process robot is a chain of hops, and each hop wakes a
process's loop (the Zenoh thread's hand-over, the drain, the handler, the publish).
uvloop (libuv) runs that wake-up in C: measured here, the multi-process ``--sim`` step
x0.90 and its CPU x0.88, with the same summary to the byte (``benchmarks/README.md``).
A run of the whole robot in one loop (``--in-process``) hands messages over with
``call_soon`` and hardly waits on a socket: there the loop makes no difference above this
machine's noise (19 pairs of 3,000-step runs, uvloop / asyncio x0.80-1.27, median x1.04); it
runs on uvloop too, so that every process runs the loop the tests run on. uvloop is a
dependency on Linux and macOS; elsewhere (Windows) asyncio's loop runs.

``MINIBUS_LOOP=asyncio`` picks asyncio's loop anyway (its debug mode, tools that patch its
internals); ``MINIBUS_LOOP=uvloop`` insists on uvloop. The choice is made per process, each
time :func:`run` is called; children inherit the variable.
"""

from __future__ import annotations

import asyncio
import os
from typing import Any, Coroutine, Literal, TypeVar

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
