"""Mock adapters: sensors report what they are told (changes only; touch: every touch),
actuators record and log every command; loading adapters from config paths."""

import pytest
from structlog.testing import capture_logs

from hardware_adapters.base import ActuatorAdapter, SensorAdapter, load_adapter
from hardware_adapters.mock.actuators import MockEyes, MockLeds, MockMotors, MockSpeaker
from hardware_adapters.mock.camera import MockCamera
from hardware_adapters.mock.photosensor import MockPhotosensor
from hardware_adapters.mock.rfid import MockRfid
from hardware_adapters.mock.touch import MockTouch
from minibus.bus.schemas import ActuatorCommand, CameraReading, LightReading, RfidReading, TouchReading
from minibus.errors import ConfigError


def test_each_mock_reads_its_devices_model():
    assert [a.model for a in (MockPhotosensor, MockRfid, MockCamera, MockTouch)] == [
        LightReading,
        RfidReading,
        CameraReading,
        TouchReading,
    ]


def test_level_mock_reports_a_reading_once_and_only_when_it_changed():
    rfid = MockRfid()
    assert rfid.poll(0.0) is None  # nothing told yet
    rfid.inject(RfidReading(tag="broccoli", t=5.0))
    assert rfid.poll(1.0) == RfidReading(tag="broccoli", t=1.0)  # stamped with the poll's t
    assert rfid.poll(2.0) is None
    rfid.inject(RfidReading(tag="broccoli"))  # same tag again: no change
    assert rfid.poll(3.0) is None
    rfid.inject(RfidReading(tag="water"))
    rfid.inject(RfidReading(tag=None))  # latest wins between polls
    assert rfid.poll(4.0) == RfidReading(tag=None, t=4.0)
    assert [r.tag for r in rfid.injected] == ["broccoli", "broccoli", "water", None]


def test_level_mock_back_to_the_reported_value_between_polls_is_no_change():
    light = MockPhotosensor()
    light.inject(LightReading(level=0.8))
    assert light.poll(0.0).level == 0.8
    light.inject(LightReading(level=0.1))
    light.inject(LightReading(level=0.8))
    assert light.poll(1.0) is None


def test_touch_mock_reports_every_touch_in_order_one_per_poll():
    touch = MockTouch()
    for gesture, intensity in [("caress", 1.0), ("caress", 1.0), ("hit", 3.0)]:
        touch.inject(TouchReading(gesture=gesture, intensity=intensity))
    polled = [touch.poll(2.0) for _ in range(4)]
    assert [(r.gesture, r.intensity, r.t) for r in polled[:3]] == [
        ("caress", 1.0, 2.0),
        ("caress", 1.0, 2.0),
        ("hit", 3.0, 2.0),
    ]
    assert polled[3] is None


def test_scenario_readings_are_injected_when_a_poll_reaches_their_time():
    light = MockPhotosensor({"scenario": [[30, {"level": 0.05}], [0, {"level": 0.9}], [90, {"level": 0.8}]]})
    trace = [(t, r.level if r else None) for t in (0.0, 10.0, 30.0, 60.0, 100.0) for r in [light.poll(t)]]
    assert trace == [(0.0, 0.9), (10.0, None), (30.0, 0.05), (60.0, None), (100.0, 0.8)]


def test_invalid_scenario_or_param_is_a_config_error():
    with pytest.raises(ConfigError, match="MockPhotosensor: invalid scenario reading: level"):
        MockPhotosensor({"scenario": [[0, {"level": 2.0}]]})
    with pytest.raises(ConfigError, match="invalid adapter_params: path"):
        MockRfid({"path": "/dev/ttyUSB0"})


def test_injecting_another_devices_reading_is_a_type_error():
    with pytest.raises(TypeError, match="MockRfid reads RfidReading, not LightReading"):
        MockRfid().inject(LightReading(level=0.5))


@pytest.mark.parametrize(
    "cls,kind", [(MockLeds, "leds"), (MockEyes, "eyes"), (MockSpeaker, "speaker"), (MockMotors, "motors")]
)
def test_mock_actuator_records_and_logs_each_command(cls, kind):
    cmds = [
        ActuatorCommand(kind=kind, command="on", params={"color": "blue"}, expression="play", t=1.0),
        ActuatorCommand(kind=kind, command="off", t=2.0),
    ]
    with capture_logs() as logs:
        actuator = cls()
        actuator.open()
        for cmd in cmds:
            actuator.apply(cmd)
        actuator.close()
    assert actuator.history == cmds
    events = [e for e in logs if e["event"] == "actuator_command"]
    assert [(e["device"], e["command"], e["params"], e["expression"]) for e in events] == [
        (kind, "on", {"color": "blue"}, "play"),
        (kind, "off", {}, None),
    ]


def test_load_adapter_builds_the_class_named_in_config():
    adapter = load_adapter("hardware_adapters.mock.rfid:MockRfid", SensorAdapter, {})
    assert isinstance(adapter, MockRfid)


@pytest.mark.parametrize(
    "path,base,message",
    [
        ("hardware_adapters.mock.rfid", SensorAdapter, "not of the form package.module:ClassName"),
        ("hardware_adapters.mock.nothing:X", SensorAdapter, "cannot load adapter"),
        ("hardware_adapters.mock.rfid:Nope", SensorAdapter, "cannot load adapter"),
        ("hardware_adapters.mock.rfid:MockRfid", ActuatorAdapter, "is not a subclass of ActuatorAdapter"),
    ],
)
def test_load_adapter_rejects_what_is_not_an_adapter(path, base, message):
    with pytest.raises(ConfigError, match=message):
        load_adapter(path, base, {})


def test_history_and_injected_readings_are_bounded():
    """~0.85 KB a step forever: a robot running for days kept every command and reading."""
    from hardware_adapters.mock.actuators import MockLeds
    from hardware_adapters.mock.rfid import MockRfid
    from minibus.bus.schemas import ActuatorCommand, RfidReading

    leds, rfid = MockLeds(), MockRfid()
    for i in range(5000):
        leds.apply(ActuatorCommand(kind="leds", command="set", params={"i": i}))
        rfid.inject(RfidReading(tag="broccoli" if i % 2 else None))
    assert len(leds.history) == 256 and leds.history.total == 5000
    assert leds.history[-1].params == {"i": 4999}  # the newest are kept
    assert len(rfid.injected) == 256 and rfid.injected[-1].tag == "broccoli"
