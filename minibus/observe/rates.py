"""Message rate and size statistics over a sliding window (``minibus hz``), pure logic.

:class:`RateStats` is fed ``(arrival time, payload size, key)`` and reports, like
``ros2 topic hz`` and ``ros2 topic bw``, over the last ``window`` messages: the rate
(messages per second between the first and last arrival of the window), the period
between arrivals (min, max, mean, standard deviation), the payload sizes (min, max,
mean) and the bandwidth (bytes per second); plus totals since the start. Thread-safe:
samples arrive on a Zenoh thread, reports are read by the loop.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from typing import Any


class RateStats:
    def __init__(self, window: int = 1000) -> None:
        if window < 2:
            raise ValueError("the window needs at least 2 messages")
        self.window = window
        self._times: deque[float] = deque(maxlen=window)
        self._sizes: deque[int] = deque(maxlen=window)
        self._keys: set[str] = set()
        self.count = 0
        self.bytes = 0
        self._lock = threading.Lock()

    def add(self, t: float, size: int, key: str = "") -> None:
        with self._lock:
            self._times.append(t)
            self._sizes.append(size)
            self._keys.add(key)
            self.count += 1
            self.bytes += size

    def report(self) -> dict[str, Any]:
        """The statistics now; fields that need two messages are ``None`` before them."""
        with self._lock:
            times, sizes, keys = list(self._times), list(self._sizes), len(self._keys)
            count, total = self.count, self.bytes
        out: dict[str, Any] = {
            "count": count,
            "bytes": total,
            "keys": keys,
            "window": len(times),
            "rate": None,
            "period_min": None,
            "period_max": None,
            "period_mean": None,
            "period_std": None,
            "size_min": None,
            "size_max": None,
            "size_mean": None,
            "bandwidth": None,
        }
        if sizes:
            out.update(size_min=min(sizes), size_max=max(sizes), size_mean=sum(sizes) / len(sizes))
        if len(times) >= 2:
            periods = [b - a for a, b in zip(times, times[1:])]
            span = times[-1] - times[0]
            mean = span / len(periods)
            out.update(
                period_min=min(periods),
                period_max=max(periods),
                period_mean=mean,
                period_std=math.sqrt(sum((p - mean) ** 2 for p in periods) / len(periods)),
            )
            if span > 0:
                out["rate"] = len(periods) / span
                out["bandwidth"] = sum(sizes[1:]) / span
        return out


def _si(value: float, unit: str) -> str:
    for scale, prefix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(value) >= scale:
            return f"{value / scale:.2f} {prefix}{unit}"
    return f"{value:.1f} {unit}"


def line(key: str, r: dict[str, Any]) -> str:
    """One human line of a report."""
    if r["count"] == 0:
        return f"{key}: no messages yet"
    if r["rate"] is None:
        return f"{key}: {r['count']} message(s) of {r['size_min']} B; a rate needs two"
    ms = lambda s: f"{s * 1e3:.3f}"  # noqa: E731
    keys = f", {r['keys']} keys" if r["keys"] > 1 else ""
    return (
        f"{key}: rate {r['rate']:.2f} Hz  period ms min {ms(r['period_min'])} max {ms(r['period_max'])} "
        f"mean {ms(r['period_mean'])} std {ms(r['period_std'])}  size B min {r['size_min']} "
        f"max {r['size_max']} mean {r['size_mean']:.1f}  bw {_si(r['bandwidth'], 'B/s')}  "
        f"(window {r['window']}, total {r['count']}{keys})"
    )
