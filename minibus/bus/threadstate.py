"""Keep the Python thread state of a Zenoh thread that runs callbacks inline.

An inline callback (``zenoh.handlers.Callback(indirect=False)``, what keeps the order of
samples across subscriptions, :func:`minibus.bus._inline`) runs on one of Zenoh's own
threads, which Python does not know. zenoh-python enters Python there with
``PyGILState_Ensure`` and leaves with ``PyGILState_Release``; for a thread without a
thread state of its own, that creates a ``PyThreadState`` on every call and destroys it
after. Measured (``benchmarks/ordered.py``, a raw flood through a router), that is most of
the cost of an inline callback: a callback that only counts took 0.15x the throughput of
zenoh-python's default callback (which runs on a Python thread), and 0.97x once the
thread's state was kept; an ordered minibus subscription went from 35k to 147k messages/s.

:func:`kept` wraps a callback so that, the first time it runs on a thread, it calls
``PyGILState_Ensure`` once more and never releases it: the thread state then outlives
each call, and the calls after that only take and give back the GIL (the GIL is still
released after each call: the outer ``PyGILState_Release`` releases it). This is what
cffi does for callbacks from threads that Python did not start. Costs: one thread state
per Zenoh thread that ever ran a callback, kept until that thread ends (Zenoh's runtime
threads live as long as the process); ``threading.local`` values set in a callback now
persist across the calls on that thread (they did not before). Where ``ctypes.pythonapi``
is missing, callbacks run as they are.
"""

from __future__ import annotations

import threading
from typing import Any, Callable

try:  # ctypes.pythonapi is a PyDLL: the call keeps the GIL, as PyGILState_Ensure needs
    import ctypes

    _ensure: Callable[[], Any] | None = ctypes.pythonapi.PyGILState_Ensure
except (ImportError, AttributeError):  # pragma: no cover - no ctypes, or not CPython
    _ensure = None

_local = threading.local()


def keep() -> bool:
    """Keep the calling thread's Python thread state for good (once per thread); whether
    it is kept (``False`` without ``ctypes.pythonapi``)."""
    if getattr(_local, "kept", False):
        return True
    if _ensure is None:
        return False
    _ensure()  # the matching PyGILState_Release is never called: the state stays
    _local.kept = True
    return True


def kept(callback: Callable[[Any], None]) -> Callable[[Any], None]:
    """``callback``, keeping the thread state of the thread it runs on from its first call."""
    if _ensure is None:  # pragma: no cover
        return callback
    local = _local

    def call(arg: Any) -> None:
        if not local.__dict__:  # this thread's first call (the state was made for it)
            keep()
        callback(arg)

    return call
