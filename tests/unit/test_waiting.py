"""One deadline wait (minibus.bus.waiting) and the test helpers that say what they waited for."""

import asyncio
import threading
import time

import pytest

from minibus.bus import waiting
from minibus.testing import poll_until, wait_until


async def test_until_returns_the_value_once_true_and_false_after_the_timeout():
    box = []
    asyncio.get_running_loop().call_later(0.05, box.append, "x")
    assert await waiting.until(lambda: box and box[0], 2.0) == "x"
    start = time.monotonic()
    assert await waiting.until(lambda: False, 0.1) is False
    # the loop's clock decides (uvloop's counts whole milliseconds): 0.1 s, give or take one
    assert 0.099 <= time.monotonic() - start < 1.0


async def test_until_wakes_on_the_event_without_polling():
    event, box, checks = asyncio.Event(), [], []

    def cond():
        checks.append(1)
        return bool(box)

    def change():
        box.append(1)
        event.set()

    asyncio.get_running_loop().call_later(0.2, change)
    assert await waiting.until(cond, 2.0, event) is True
    assert len(checks) == 2  # once before the wait, once when the event came: no polling


async def test_until_takes_a_coroutine_condition():
    calls = []

    async def asked():
        await asyncio.sleep(0)  # a condition that awaits
        calls.append(1)
        return len(calls) >= 3

    assert await waiting.until(asked, 2.0, interval=0.001) is True
    assert len(calls) == 3


async def test_until_does_not_swallow_a_cancellation():
    task = asyncio.ensure_future(waiting.until(lambda: False, 10.0, asyncio.Event()))
    await asyncio.sleep(0.01)  # the task is inside its wait when it is cancelled
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task


def test_poll_sees_what_another_thread_does_and_times_out():
    box = []
    threading.Timer(0.05, box.append, ["y"]).start()
    assert waiting.poll(lambda: box and box[0], 2.0) == "y"
    start = time.monotonic()
    assert waiting.poll(lambda: 0, 0.05) is False
    assert time.monotonic() - start >= 0.05


async def test_a_test_timeout_says_what_was_waited_for_and_what_was_seen():
    with pytest.raises(AssertionError, match=r"timed out after 0.05 s waiting for the 3rd ack; seen: \[1, 2\]"):
        await wait_until(lambda: False, 0.05, "the 3rd ack", seen=lambda: [1, 2])
    with pytest.raises(AssertionError, match=r"^timed out after 0.05 s waiting for a child to exit$"):
        poll_until(lambda: False, 0.05, "a child to exit")
    assert poll_until(lambda: 7, 1.0, "seven") == 7
