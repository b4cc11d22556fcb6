"""``minibus view`` against a running ``--sim`` robot, watched by a real WebSocket client."""

from __future__ import annotations

import asyncio
import copy

from minibus.bus.schemas import Decision, Dopamine
from minibus.config.runtime import REPO_ROOT, read_yaml
from minibus.testing import free_port, wait_until
from minibus.testing.wsclient import SUBPROTOCOL, FoxgloveClient

ROBOT = read_yaml(REPO_ROOT / "config" / "robot.yaml")


def robot() -> dict:
    raw = copy.deepcopy(ROBOT)
    raw["supervisor"].update(health_period=0.2)
    return raw


async def _watch(port: int, deadline: float = 60.0) -> tuple[dict, list[Dopamine], Decision]:
    loop = asyncio.get_running_loop()
    end = loop.time() + deadline

    async def connected() -> FoxgloveClient | None:
        try:
            client = FoxgloveClient(f"ws://127.0.0.1:{port}")
            await client.__aenter__()
            return client
        except OSError:
            return None

    # the view's server comes up a moment after its process starts
    client = await wait_until(connected, deadline, f"the view's WebSocket on port {port}", interval=0.2)
    try:
        assert client.subprotocol == SUBPROTOCOL
        channels = await client.wait_for_topics(["/dopamine/eat", "/decision", "/homeostasis/state"])
        await client.subscribe("/dopamine/eat", "/decision")
        seen: list[Dopamine] = []
        decision = None
        while len(seen) < 2 or decision is None:
            topic, _, payload = await client.next_message(timeout=max(0.1, end - loop.time()))
            if topic == "/dopamine/eat":
                seen.append(Dopamine.model_validate_json(payload))
            elif topic == "/decision":
                decision = Decision.model_validate_json(payload)
        return channels, seen, decision
    finally:
        await client.__aexit__(None, None, None)


def test_view_shows_the_dopamine_of_a_running_sim_robot(cli_factory):
    cli = cli_factory(robot())
    # a long lock-stepped run: it is still going when the client watches, and is killed after
    cli.up("--sim", "--steps", "200000")
    port = free_port()
    view = cli.start("view", "--port", str(port))
    channels, seen, decision = asyncio.run(_watch(port))
    assert channels["/dopamine/eat"]["schemaName"] == "Dopamine"
    assert all(d.action == "eat" for d in seen) and seen[1].step > seen[0].step
    assert decision.step >= 0
    view.send_signal(2)  # Ctrl-C: a clean stop
    out, err = cli.finish(view)
    assert view.returncode == 0, err[-2000:]
    assert f"ws://127.0.0.1:{port}" in err
