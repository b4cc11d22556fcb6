"""Logging follows ``sys.stderr`` as it is when a line is written."""

import io
import sys

import structlog

from minibus import log


def test_logs_go_to_the_stderr_of_the_moment_not_a_closed_one(monkeypatch):
    log.configure("info")
    first = io.StringIO()
    monkeypatch.setattr(sys, "stderr", first)
    structlog.get_logger().error("first_line")
    assert "first_line" in first.getvalue()
    first.close()  # as pytest closes a finished test's capture
    second = io.StringIO()
    monkeypatch.setattr(sys, "stderr", second)
    structlog.get_logger().error("second_line")  # was: ValueError: I/O operation on closed file
    assert "second_line" in second.getvalue()
