"""The event loop of minibus processes: uvloop where installed, asyncio's own on request."""

from __future__ import annotations

import asyncio
import inspect
import sys

import pytest

from minibus.errors import UserError
from minibus.run import loop as event_loop


async def _loop_type() -> str:
    return type(asyncio.get_running_loop()).__module__


def test_uvloop_runs_by_default(monkeypatch):
    monkeypatch.delenv(event_loop.ENV, raising=False)
    expected = "asyncio" if sys.platform == "win32" else "uvloop"  # a dependency but on Windows
    assert event_loop.kind() == expected
    assert event_loop.run(_loop_type()).startswith(expected)


def test_asyncio_on_request(monkeypatch):
    monkeypatch.setenv(event_loop.ENV, "asyncio")
    assert event_loop.kind() == "asyncio"
    assert event_loop.run(_loop_type()).startswith("asyncio")


def test_the_coroutine_result_comes_back(monkeypatch):
    async def answer() -> int:
        await asyncio.sleep(0)  # a coroutine that awaits
        return 42

    for kind in ("asyncio", "uvloop") if sys.platform != "win32" else ("asyncio",):
        monkeypatch.setenv(event_loop.ENV, kind)
        assert event_loop.run(answer()) == 42


def test_a_bad_choice_is_a_user_error_and_the_coroutine_is_closed(monkeypatch):
    monkeypatch.setenv(event_loop.ENV, "trio")

    async def never() -> None:  # pragma: no cover - must not run
        raise AssertionError("ran")

    coro = never()
    with pytest.raises(UserError, match="MINIBUS_LOOP='trio'"):
        event_loop.run(coro)
    # closed, not left to be garbage-collected with "coroutine ... was never awaited"
    assert inspect.getcoroutinestate(coro) == inspect.CORO_CLOSED
