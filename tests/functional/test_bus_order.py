"""Message order across subscriptions, end to end over a router, and what it rests on.

The lock-stepped clock and every phase of a step rely on a service receiving what was
published in the order it was published, whatever key it came on. zenoh-python keeps that
order only when callbacks run inline on the thread that received the sample
(``zenoh.handlers.Callback(indirect=False)``, marked unstable upstream); its default runs
each subscriber's callback on a thread of its own and loses it. These tests fail if an
upgrade of zenoh (or a change of the bus) loses the guarantee.
"""

from __future__ import annotations

import re
import tomllib
from importlib.metadata import version
from pathlib import Path

from minibus.bus.schemas import Stimulus, Vocabulary
from minibus.testing import Recorder, merged

KEYS = 6
ROUNDS = 100
VOCAB = Vocabulary(stimuli=frozenset({"broccoli"}))


async def test_order_is_kept_across_six_subscriptions(router):
    sender, receiver = await router.bus(vocabulary=VOCAB), await router.bus(vocabulary=VOCAB)
    keys = [f"{receiver.keys.prefix}/order/{i}" for i in range(KEYS)]
    seen: list[int] = []
    for key in keys:  # one subscription per key: order across them is the bus's, not Zenoh's per-key order
        receiver.subscribe(key, Stimulus, lambda msg: seen.append(msg.step))
    recorders = [await Recorder(receiver, key, Stimulus).start() for key in keys]
    n = KEYS * ROUNDS
    for step in range(n):
        sender.publish(keys[step % KEYS], Stimulus(name="broccoli", present=True, step=step))
    await recorders[-1].wait_for(ROUNDS, timeout=10)
    for rec in recorders:
        await rec.wait_for(ROUNDS, timeout=5)
    assert seen == list(range(n))  # every message, in publication order, across the six keys
    assert [msg.step for _, msg in merged(*recorders)] == list(range(n))


def test_zenoh_is_pinned_to_the_range_the_order_was_tested_with():
    """``pyproject.toml`` admits only the zenoh minor release these tests ran on, and the
    installed one is in it: a newer zenoh must pass this module before the pin moves."""
    pyproject = tomllib.loads((Path(__file__).resolve().parents[2] / "pyproject.toml").read_text())
    spec = next(d for d in pyproject["project"]["dependencies"] if d.startswith("eclipse-zenoh"))
    lower = re.search(r">=\s*([\d.]+)", spec)
    upper = re.search(r"<\s*([\d.]+)", spec)
    assert lower and upper, spec
    lo = tuple(int(x) for x in lower.group(1).split("."))
    hi = tuple(int(x) for x in upper.group(1).split("."))
    assert hi[:1] == lo[:1] and len(hi) >= 2 and hi[1] == lo[1] + 1, f"{spec}: not one minor release"
    installed = tuple(int(x) for x in version("eclipse-zenoh").split(".")[:3])
    assert lo <= installed < hi, f"installed zenoh {installed} outside {spec}"
