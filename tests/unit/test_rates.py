"""``minibus hz`` statistics over a sliding window, from scripted arrival times."""

from __future__ import annotations

import math

import pytest

from minibus.observe.rates import RateStats, line


def test_rate_period_size_and_bandwidth_of_a_window():
    stats = RateStats(window=4)
    assert stats.report()["rate"] is None and line("k", stats.report()) == "k: no messages yet"
    stats.add(10.0, 100, "a")
    assert stats.report()["rate"] is None and stats.report()["size_min"] == 100
    for t, size in ((10.1, 200), (10.3, 300), (10.4, 100)):
        stats.add(t, size, "b")
    r = stats.report()
    assert r["count"] == 4 and r["bytes"] == 700 and r["keys"] == 2 and r["window"] == 4
    assert r["rate"] == pytest.approx(3 / 0.4)
    assert (r["period_min"], r["period_max"]) == (pytest.approx(0.1), pytest.approx(0.2))
    assert r["period_mean"] == pytest.approx(0.4 / 3)
    mean = 0.4 / 3
    assert r["period_std"] == pytest.approx(math.sqrt(((0.1 - mean) ** 2 * 2 + (0.2 - mean) ** 2) / 3))
    assert (r["size_min"], r["size_max"], r["size_mean"]) == (100, 300, 175)
    assert r["bandwidth"] == pytest.approx(600 / 0.4)  # bytes after the first arrival, over the span
    stats.add(12.4, 500, "b")  # the window slides: the first arrival leaves it, totals keep it
    r = stats.report()
    assert r["count"] == 5 and r["bytes"] == 1200 and r["window"] == 4
    assert r["period_max"] == pytest.approx(2.0) and r["size_min"] == 100 and r["size_max"] == 500
    assert r["rate"] == pytest.approx(3 / 2.3)
    assert "rate 1.30 Hz" in line("k", r) and "2 keys" in line("k", r)


def test_window_needs_two_messages():
    with pytest.raises(ValueError):
        RateStats(window=1)
