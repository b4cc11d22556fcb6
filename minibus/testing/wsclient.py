"""A minimal Foxglove WebSocket client, for tests and benchmarks of ``minibus view``.

It speaks the server side of foxglove-sdk's protocol (subprotocol ``foxglove.sdk.v1``,
the Foxglove ws-protocol): the server sends ``serverInfo`` and ``advertise`` as JSON
text; the client sends ``subscribe`` with its own subscription ids; each message then
arrives as a binary frame ``0x01 | subscription id (u32 LE) | log time ns (u64 LE) |
payload``. Needs the ``websockets`` package (the ``dev`` extra).

::

    async with FoxgloveClient(f"ws://127.0.0.1:{port}") as fg:
        channels = await fg.wait_for_topics(["/dopamine/eat"])
        await fg.subscribe("/dopamine/eat")
        topic, log_time, payload = await fg.next_message()
"""

from __future__ import annotations

import asyncio
import json
import struct
from typing import Any

from minibus.bus import waiting

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01


def decode_message_data(frame: bytes) -> tuple[int, int, bytes]:
    """``(subscription id, log time ns, payload)`` of a binary MessageData frame."""
    if len(frame) < 13 or frame[0] != MESSAGE_DATA:
        raise ValueError(f"not a MessageData frame (opcode {frame[:1].hex() or 'none'}, {len(frame)} bytes)")
    sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
    return sub_id, log_time, bytes(frame[13:])


class FoxgloveClient:
    """Connects, keeps the advertised channels, subscribes by topic, yields messages."""

    def __init__(self, url: str, timeout: float = 5.0) -> None:
        self.url, self.timeout = url, timeout
        self.ws = None
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[str, dict[str, Any]] = {}  # topic -> advertised channel
        self._subs: dict[int, str] = {}  # subscription id -> topic
        self._messages: asyncio.Queue[tuple[str, int, bytes]] = asyncio.Queue()
        self._advertised = asyncio.Event()
        self._reader: asyncio.Task | None = None

    async def __aenter__(self) -> FoxgloveClient:
        import websockets

        self.ws = await asyncio.wait_for(
            websockets.connect(self.url, subprotocols=[SUBPROTOCOL], max_size=None), self.timeout
        )
        self._reader = asyncio.get_running_loop().create_task(self._read())
        return self

    async def __aexit__(self, *exc) -> None:
        if self._reader is not None:
            self._reader.cancel()
            await asyncio.gather(self._reader, return_exceptions=True)
        if self.ws is not None:
            await asyncio.wait_for(self.ws.close(), self.timeout)

    @property
    def subprotocol(self) -> str | None:
        return self.ws.subprotocol if self.ws is not None else None

    async def _read(self) -> None:
        async for frame in self.ws:
            if isinstance(frame, bytes):
                if frame[:1] == bytes([MESSAGE_DATA]):
                    sub_id, log_time, payload = decode_message_data(frame)
                    self._messages.put_nowait((self._subs.get(sub_id, "?"), log_time, payload))
                continue
            op = json.loads(frame)
            if op.get("op") == "serverInfo":
                self.server_info = op
            elif op.get("op") == "advertise":
                for ch in op["channels"]:
                    self.channels[ch["topic"]] = ch
                self._advertised.set()
            elif op.get("op") == "unadvertise":
                ids = set(op["channelIds"])
                self.channels = {t: c for t, c in self.channels.items() if c["id"] not in ids}

    async def wait_for_topics(self, topics: list[str], timeout: float | None = None) -> dict[str, dict]:
        """The advertised channels, once every topic of ``topics`` is among them."""
        if not await waiting.until(
            lambda: set(topics) <= set(self.channels), timeout or self.timeout, self._advertised
        ):
            raise AssertionError(
                f"topics {sorted(set(topics) - set(self.channels))} not advertised "
                f"within {timeout or self.timeout} s (advertised: {sorted(self.channels)})"
            )
        return self.channels

    async def subscribe(self, *topics: str) -> None:
        subs = []
        for topic in topics:
            sub_id = len(self._subs) + 1
            self._subs[sub_id] = topic
            subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        await self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    async def next_message(self, timeout: float | None = None) -> tuple[str, int, bytes]:
        """``(topic, log time ns, payload)`` of the next message of a subscription."""
        return await asyncio.wait_for(self._messages.get(), timeout or self.timeout)
