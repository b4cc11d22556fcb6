"""The stream hand-over (minibus.bus.stream.HandOver) is bounded in bytes as well as in count:
a flood of big payloads drops (and counts) what is beyond the budget, in order."""

import asyncio

from minibus.bus.stream import HandOver


async def test_a_fifo_hand_over_drops_what_is_beyond_its_byte_budget_and_counts_it():
    got: list = []
    dropped: list[int] = []
    loop = asyncio.get_running_loop()
    h = HandOver(
        loop,
        lambda items, n: (got.extend(items), dropped.append(n)),
        latest=False,
        room=lambda: 1000,
        size=len,
        max_bytes=1000,
    )
    h.put([b"a" * 400, b"b" * 400, b"c" * 400, b"d" * 10])  # the third is over the budget: dropped alone
    assert h.pending() == 3
    h.put([b"e" * 200, b"g" * 100])  # 810 + 200 is over, 810 + 100 is not
    await asyncio.sleep(0)  # one turn of the loop: the hand-over's callback runs
    assert got == [b"a" * 400, b"b" * 400, b"d" * 10, b"g" * 100] and sum(dropped) == 2
    h.put([b"f" * 900])  # taken by the loop: the budget is free again
    await asyncio.sleep(0)  # one turn of the loop: the hand-over's callback runs
    assert got[-1] == b"f" * 900 and sum(dropped) == 2
    h.put([b"z" * 5000])  # bigger than the whole budget: still taken into an empty hand-over
    await asyncio.sleep(0)  # one turn of the loop: the hand-over's callback runs
    assert got[-1] == b"z" * 5000 and sum(dropped) == 2


async def test_a_latest_hand_over_keeps_only_the_newest_whatever_its_size():
    got: list = []
    loop = asyncio.get_running_loop()
    h = HandOver(loop, lambda items, n: got.extend(items), latest=True, room=lambda: 1, size=len, max_bytes=10)
    h.put([b"old", b"x" * 50])
    await asyncio.sleep(0)  # one turn of the loop: the hand-over's callback runs
    assert got == [b"x" * 50]
