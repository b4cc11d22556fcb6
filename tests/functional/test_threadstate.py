"""Zenoh's threads keep their Python thread state across inline callbacks (minibus.bus.threadstate):
without it, one is made and destroyed per sample (``benchmarks/ordered.py``: an inline
callback that only counts ran at 0.15x zenoh-python's default callback; kept, 0.97x)."""

from __future__ import annotations

import threading
import time
from collections import defaultdict

from minibus.bus import threadstate
from minibus.bus.mailbox import _inline

SAMPLES = 200


def test_a_zenoh_thread_keeps_its_thread_state_from_one_inline_callback_to_the_next(router):
    sender, receiver = router.session(), router.session()
    local = threading.local()  # lives in a thread state: a new state per call starts it afresh
    seen: dict[int, list[int]] = defaultdict(list)
    done = threading.Event()
    count = [0]

    def on_sample(sample) -> None:
        calls = getattr(local, "calls", 0)
        seen[threading.get_ident()].append(calls)
        local.calls = calls + 1
        count[0] += 1
        if count[0] >= SAMPLES:
            done.set()

    key = "mini/mini/test/threadstate"
    sub = receiver.declare_subscriber(key, _inline(on_sample))
    try:
        time.sleep(0.2)  # the route to the subscriber
        pub = sender.declare_publisher(key)
        for _i in range(SAMPLES):
            pub.put(b"x")
        assert done.wait(10), f"{count[0]} of {SAMPLES} samples arrived"
    finally:
        sub.undeclare()
    assert threading.get_ident() not in seen  # they ran on Zenoh's threads
    for ident, calls in seen.items():  # each thread's calls saw the ones before it on that thread
        assert calls == list(range(len(calls))), f"thread {ident}: {calls[:10]}..."
    assert max(len(c) for c in seen.values()) > 1


def test_keep_is_once_per_thread_and_harmless_on_a_python_thread():
    results = []
    t = threading.Thread(target=lambda: results.extend([threadstate.keep(), threadstate.keep()]))
    t.start()
    t.join(5)
    assert results == [True, True] and not t.is_alive()
