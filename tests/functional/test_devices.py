"""Sensor and actuator services over real in-process Zenoh sessions (the harness).

Sim mode: a reading told to a mock on ``mock/<device>`` is published on
``sensor/<device>`` on the service's SENSE tick, then acknowledged. Real time: it is
published at once (the fast path) and not again on the tick.
"""

import pytest

from minibus.bus.schemas import ActuatorCommand, Health, LightReading, RfidReading, Tick, TickAck, TouchReading
from minibus.errors import ConfigError
from minibus.service import Phase
from minibus.testing import ServiceHarness, wait_until
from services.actuators import ActuatorService
from services.sensors import SensorService

MOCK = {
    "photosensor": "hardware_adapters.mock.photosensor:MockPhotosensor",
    "rfid": "hardware_adapters.mock.rfid:MockRfid",
    "touch": "hardware_adapters.mock.touch:MockTouch",
}


def tick(step, mode="sim", phase=Phase.SENSE):
    return Tick(step=step, phase=phase, t=float(step), dt=1.0, mode=mode)


def sensor(h, device, adapter=None, **adapter_params):
    return h.service(
        SensorService,
        device,
        {"device": device, "adapter": adapter or MOCK[device], "adapter_params": adapter_params},
        health_period=0.05,
    )


async def eventually(predicate, timeout=2.0, what="condition"):
    """Wait (bounded) until ``predicate()`` holds: for state inside an in-process service."""
    await wait_until(predicate, timeout, what, interval=0.005)


async def test_mock_rfid_reading_is_published_on_the_sense_tick_then_acknowledged(router):
    async with ServiceHarness(router) as h:
        readings = await h.record(h.keys.sensor("rfid"), RfidReading)
        acks = await h.record(h.keys.clock_ack("rfid"), TickAck)
        rfid = sensor(h, "rfid")
        await h.start(rfid)
        h.tick(tick(0))  # sim mode from now on; nothing to report yet
        await acks.wait_for(1)
        h.publish(h.keys.mock("rfid"), RfidReading(tag="broccoli"))
        await eventually(lambda: rfid.adapter.injected, what="the reading to reach the mock")
        h.tick(tick(1, phase=Phase.WORLD))  # another phase: ignored
        h.tick(tick(1))
        await acks.wait_for(2)
        assert readings.items == [("mini/mini/sensor/rfid", RfidReading(tag="broccoli", t=1.0))]
        assert [(a.service, a.step, a.phase) for a in acks.messages] == [("rfid", 0, 1), ("rfid", 1, 1)]
        h.tick(tick(2))  # unchanged: acknowledged, nothing published
        await acks.wait_for(3)
        assert len(readings) == 1


async def test_realtime_mock_reading_is_published_at_once_and_not_again_on_the_tick(router):
    async with ServiceHarness(router) as h:
        readings = await h.record(h.keys.sensor("rfid"), RfidReading)
        acks = await h.record(h.keys.clock_ack("rfid"), TickAck)
        await h.start(sensor(h, "rfid"))
        h.publish(h.keys.mock("rfid"), RfidReading(tag="water", t=0.5))  # no tick yet: real time
        ((_, first),) = await readings.wait_for(1)
        assert first == RfidReading(tag="water", t=0.5)
        h.tick(tick(3, mode="realtime"))
        await acks.wait_for(1)
        h.publish(h.keys.mock("rfid"), RfidReading(tag=None))
        await readings.wait_for(2)
        assert readings.messages[1].tag is None and readings.messages[1].t >= 3.0  # the last tick's t + wall time
        assert len(readings) == 2


async def test_touches_in_sim_mode_are_all_published_in_order_on_the_tick(router):
    async with ServiceHarness(router) as h:
        touches = await h.record(h.keys.sensor("touch"), TouchReading)
        acks = await h.record(h.keys.clock_ack("touch"), TickAck)
        touch = sensor(h, "touch")
        await h.start(touch)
        h.tick(tick(0))
        await acks.wait_for(1)
        for gesture, intensity in [("caress", 1.0), ("hit", 2.0), ("caress", 3.0)]:
            h.publish(h.keys.mock("touch"), TouchReading(gesture=gesture, intensity=intensity))
        await eventually(lambda: len(touch.adapter.injected) == 3, what="three touches (FIFO, none dropped)")
        assert len(touches) == 0  # sim mode: nothing before the tick
        h.tick(tick(1))
        await acks.wait_for(2)
        assert [(m.gesture, m.intensity, m.t) for m in touches.messages] == [
            ("caress", 1.0, 1.0),
            ("hit", 2.0, 1.0),
            ("caress", 3.0, 1.0),
        ]


async def test_real_photosensor_reports_a_changed_level_on_its_ticks(router, tmp_path):
    raw = tmp_path / "in_illuminance_raw"
    raw.write_text("900\n")
    async with ServiceHarness(router) as h:
        levels = await h.record(h.keys.sensor("photosensor"), LightReading)
        acks = await h.record(h.keys.clock_ack("photosensor"), TickAck)
        light = sensor(
            h, "photosensor", "hardware_adapters.real.photosensor:IioPhotosensor", path=str(raw), max_raw=1000
        )
        assert light.subscriptions() == []  # a real device: no mock/<device> input
        await h.start(light)
        h.tick(tick(0))
        await acks.wait_for(1)
        raw.write_text("50\n")  # lights off
        h.tick(tick(1))
        await acks.wait_for(2)
        h.tick(tick(2))
        await acks.wait_for(3)
        assert [(m.level, m.t) for m in levels.messages] == [(0.9, 0.0), (0.05, 1.0)]


async def test_invalid_mock_payloads_are_rejected_and_counted_and_the_service_goes_on(router):
    async with ServiceHarness(router) as h:
        health = await h.record(h.keys.health("photosensor"), Health)
        levels = await h.record(h.keys.sensor("photosensor"), LightReading)
        await h.start(sensor(h, "photosensor"))
        # one at a time: the mock input is latest-wins, so a newer sample would supersede it
        bad = [b"not json", b'{"level": 1.5}', b'{"tag": "broccoli"}']  # the last: another device's reading
        for n, payload in enumerate(bad, 1):
            h.publish_raw(h.keys.mock("photosensor"), payload)
            await health.wait_until(lambda ms: ms and ms[-1].rejected == n)
        h.publish(h.keys.mock("photosensor"), LightReading(level=0.2))
        ((_, msg),) = await levels.wait_for(1)
        assert msg.level == 0.2
        await health.wait_until(lambda ms: ms and ms[-1].msgs_in == 1)
        last = health.messages[-1]
        assert (last.state, last.rejected, last.errors) == ("running", 3, 0)


async def test_actuator_commands_reach_the_mock_adapter_in_order(router):
    async with ServiceHarness(router) as h:
        health = await h.record(h.keys.health("leds"), Health)
        leds = h.service(
            ActuatorService,
            "leds",
            {"kind": "leds", "adapter": "hardware_adapters.mock.actuators:MockLeds"},
            health_period=0.05,
        )
        await h.start(leds)
        sent = [
            ActuatorCommand(kind="leds", command="on", params={"color": "red"}, expression="eat"),
            ActuatorCommand(kind="leds", command="off"),
        ]
        h.publish(h.keys.actuator("leds"), sent[0])
        h.publish(h.keys.actuator("leds"), ActuatorCommand(kind="eyes", command="blink"))  # not ours: skipped
        h.publish_raw(h.keys.actuator("leds"), b'{"kind": "leds"}')  # no command: rejected
        h.publish(h.keys.actuator("leds"), sent[1])
        await eventually(lambda: len(leds.adapter.history) == 2, what="two commands applied")
        await health.wait_until(lambda ms: ms and ms[-1].rejected == 1 and ms[-1].msgs_in == 3)
        assert leds.adapter.history == sent and leds.applied == 2


async def test_real_eyes_adapter_writes_the_commands_it_receives(router, tmp_path):
    port = tmp_path / "ttyEYES"
    port.write_text("")
    async with ServiceHarness(router) as h:
        eyes = h.service(
            ActuatorService,
            "eyes",
            {
                "kind": "eyes",
                "adapter": "hardware_adapters.real.lines:SerialEyes",
                "adapter_params": {"path": str(port), "format": "text", "template": "EYES {command} {color}"},
            },
        )
        await h.start(eyes)
        h.publish(h.keys.actuator("eyes"), ActuatorCommand(kind="eyes", command="show", params={"color": "blue"}))
        await eventually(lambda: port.read_text() == "EYES show blue\n", what="the line on the port")


async def test_a_missing_device_stops_the_service_at_start_with_a_config_error(router, tmp_path):
    async with ServiceHarness(router) as h:
        missing = tmp_path / "ttyUSB7"
        service = sensor(h, "rfid", "hardware_adapters.real.rfid:SerialRfid", path=str(missing))
        with pytest.raises(AssertionError, match="exited while starting") as err:
            await h.start(service)
        assert isinstance(err.value.__cause__, ConfigError) and str(missing) in str(err.value.__cause__)


def test_an_adapter_for_another_device_or_kind_is_a_config_error():
    from minibus.testing import service

    with pytest.raises(ConfigError, match="does not read a photosensor"):
        service(SensorService, "light", {"device": "photosensor", "adapter": MOCK["rfid"]})
    with pytest.raises(ConfigError, match="drives leds, not speaker"):
        service(ActuatorService, "speaker", {"kind": "speaker", "adapter": "hardware_adapters.mock.actuators:MockLeds"})
    with pytest.raises(ConfigError, match="unknown sensor kind 'sonar'; known: camera, photosensor, rfid, touch"):
        service(SensorService, "x", {"device": "sonar", "adapter": MOCK["rfid"]})
    with pytest.raises(ConfigError, match="unknown actuator kind 'arm'"):
        service(ActuatorService, "x", {"kind": "arm", "adapter": "hardware_adapters.mock.actuators:MockLeds"})
