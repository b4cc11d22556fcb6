"""The examples of docs/testing.md run as written."""

from __future__ import annotations

import asyncio
import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[2] / "docs" / "testing.md"
BLOCKS = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)


def test_the_guide_has_its_two_examples():
    assert len(BLOCKS) == 2


@pytest.mark.parametrize("block", BLOCKS, ids=["memory-bus", "check-service"])
def test_each_example_of_the_guide_runs_and_its_tests_pass(block):
    namespace: dict = {}
    exec(compile(block, str(DOC), "exec"), namespace)
    tests = [f for name, f in namespace.items() if name.startswith("test_") and callable(f)]
    assert len(tests) == 1
    result = tests[0]()
    if asyncio.iscoroutine(result):
        from minibus.run import loop as event_loop

        event_loop.run(result)
