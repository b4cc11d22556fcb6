"""Waiting for a condition until a deadline, written once.

:func:`until` (in the event loop) and :func:`poll` (on a plain thread) wait until
``cond()`` is true or ``timeout`` seconds have passed, and return its (true) value or
``False``:
the caller decides what a timeout means (a clock that moves on, a run that fails, a
test's assertion: :func:`minibus.testing.wait_until` and :func:`minibus.testing.poll_until`
say what was waited for). ``cond`` is checked once more after the last wait, so a
condition that came true as time ran out counts.

With an ``event`` (set by whoever changes what ``cond`` reads), :func:`until` wakes as
soon as the event is set instead of polling every ``interval``.
"""

from __future__ import annotations

import asyncio
import inspect
import time
from collections.abc import Callable
from typing import Any, Literal, TypeVar

T = TypeVar("T")


async def until(
    cond: Callable[[], Any], timeout: float, event: asyncio.Event | None = None, *, interval: float | None = None
) -> Any:
    """Wait in the loop until ``cond()`` is true (return its value) or ``timeout`` passes
    (return ``False``).

    ``cond`` may be a coroutine function (a condition that asks the bus, say). Without
    ``event`` it is checked every ``interval`` seconds (default 0.01); with one, whenever
    the event is set, and also every ``interval`` seconds if given (for what changes
    without setting it)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while True:
        value = cond()
        if inspect.isawaitable(value):
            value = await value
        if value:
            return value
        remaining = deadline - loop.time()
        if remaining <= 0:
            return False
        if event is None:
            await asyncio.sleep(min(interval or 0.01, remaining))
            continue
        event.clear()  # no await since cond() was checked: no set can be lost
        try:
            # asyncio.timeout, not wait_for: on Python 3.11 wait_for can swallow a
            # cancellation that arrives as the wait ends, and a caller (the clock) would go
            # on after it was cancelled (a supervisor would then never finish stopping)
            async with asyncio.timeout(remaining if interval is None else min(interval, remaining)):
                await event.wait()
        except TimeoutError:
            pass


def poll(cond: Callable[[], T], timeout: float, interval: float = 0.01) -> T | Literal[False]:
    """Check ``cond()`` every ``interval`` seconds until it is true (return its value) or
    ``timeout`` passes (return ``False``); for threads and processes, outside the loop."""
    deadline = time.monotonic() + timeout
    while not (value := cond()):
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        time.sleep(min(interval, remaining))
    return value
