"""Waiting for a condition until a deadline, written once.

:func:`until` (in the event loop) and :func:`poll` (on a plain thread) wait until
``cond()`` is true or ``timeout`` seconds have passed, and return whether it came true:
the caller decides what a timeout means (a clock that moves on, a run that fails, a
test's assertion: :func:`minibus.testing.wait_until` and :func:`minibus.testing.poll_until`
say what was waited for). ``cond`` is checked once more at the deadline, so a condition
that came true as time ran out counts.

With an ``event`` (set by whoever changes what ``cond`` reads), :func:`until` wakes as
soon as the event is set instead of polling every ``interval``.
"""

from __future__ import annotations

import asyncio
import time
from typing import Any, Callable


async def until(cond: Callable[[], Any], timeout: float, event: asyncio.Event | None = None, *,
                interval: float = 0.01) -> bool:
    """Wait in the loop until ``cond()`` is true (``True``) or ``timeout`` passes (``False``)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not cond():
        remaining = deadline - loop.time()
        if remaining <= 0:
            return bool(cond())
        if event is None:
            await asyncio.sleep(min(interval, remaining))
            continue
        event.clear()  # no await since cond() was checked: no set can be lost
        try:
            # asyncio.timeout, not wait_for: on Python 3.11 wait_for can swallow a
            # cancellation that arrives as the wait ends, and a caller (the clock) would go
            # on after it was cancelled (seen: a supervisor that never finished stopping)
            async with asyncio.timeout(remaining):
                await event.wait()
        except TimeoutError:
            return bool(cond())
    return True


def poll(cond: Callable[[], Any], timeout: float, interval: float = 0.01) -> bool:
    """Check ``cond()`` every ``interval`` seconds until it is true (``True``) or
    ``timeout`` passes (``False``); for threads and processes, outside the loop."""
    deadline = time.monotonic() + timeout
    while not cond():
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return bool(cond())
        time.sleep(min(interval, remaining))
    return True
