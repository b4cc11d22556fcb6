"""Keep the Python thread state of a Zenoh thread that runs callbacks inline.

An inline callback (``zenoh.handlers.Callback(indirect=False)``, which keeps the order of
samples across subscriptions) runs on a Zenoh thread Python does not know; zenoh-python
enters Python there with ``PyGILState_Ensure``/``Release``, which creates and destroys a
``PyThreadState`` on every call, most of such a callback's cost. :func:`kept` wraps a
callback so that on its first call on a thread it calls ``PyGILState_Ensure`` once more
and never releases it: the thread state outlives each call, while the GIL is still
released after each (what cffi does for callbacks from foreign threads).

Costs: one thread state per Zenoh thread that ever ran a callback, kept until the thread
ends; ``threading.local`` values set in a callback persist across calls on that thread.
Where ``ctypes.pythonapi`` is missing, callbacks run as they are.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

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
