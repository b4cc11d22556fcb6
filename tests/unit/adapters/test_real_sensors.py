"""Real sensor adapters against devices the test creates: a sysfs-like IIO file, a FIFO
and a growing file for the serial RFID reader, a JSON-lines face feed, and a file of
evdev ``input_event`` structs."""

import json
import os

import pytest
from structlog.testing import capture_logs

from hardware_adapters.real.camera import FaceFeedCamera
from hardware_adapters.real.photosensor import IioPhotosensor
from hardware_adapters.real.rfid import SerialRfid
from hardware_adapters.real.touch import EV_ABS, EV_KEY, EV_SYN, EVENT, EvdevTouch
from minibus.bus.schemas import CameraReading, LightReading, RfidReading
from minibus.errors import ConfigError

BTN_TOUCH, ABS_PRESSURE = 330, 24


def events(e) -> list[dict]:
    return [x for x in e if x["log_level"] == "warning"]


# -- photosensor (IIO sysfs) -------------------------------------------------------------


def test_photosensor_scales_raw_to_level_and_reports_changes_only(tmp_path):
    raw = tmp_path / "in_illuminance_raw"
    raw.write_text("1024\n")
    sensor = IioPhotosensor({"path": str(raw), "max_raw": 4096})
    sensor.open()
    assert sensor.poll(0.0) == LightReading(level=0.25, t=0.0)
    assert sensor.poll(1.0) is None  # same value
    raw.write_text("4096\n")
    assert sensor.poll(2.0) == LightReading(level=1.0, t=2.0)
    raw.write_text("9999\n")  # above max_raw reads as full brightness: no change
    assert sensor.poll(3.0) is None
    raw.write_text("0\n")
    assert sensor.poll(4.0).level == 0.0


def test_photosensor_min_delta_ignores_small_flicker(tmp_path):
    raw = tmp_path / "raw"
    raw.write_text("500")
    sensor = IioPhotosensor({"path": str(raw), "max_raw": 1000, "min_delta": 0.05})
    sensor.open()
    assert sensor.poll(0.0).level == 0.5
    raw.write_text("520")
    assert sensor.poll(1.0) is None
    raw.write_text("600")
    assert sensor.poll(2.0).level == 0.6


def test_photosensor_missing_device_at_open_is_a_config_error_naming_the_path(tmp_path):
    path = tmp_path / "iio:device0" / "in_illuminance_raw"
    with pytest.raises(ConfigError, match=f"no device at {path}"):
        IioPhotosensor({"path": str(path), "max_raw": 10}).open()


def test_photosensor_garbage_or_vanished_file_warns_once_and_recovers(tmp_path):
    raw = tmp_path / "raw"
    raw.write_text("10")
    with capture_logs() as logs:
        sensor = IioPhotosensor({"path": str(raw), "max_raw": 100})
        sensor.open()
        assert sensor.poll(0.0).level == 0.1
        raw.write_text("bogus")
        assert sensor.poll(1.0) is None and sensor.poll(2.0) is None
        raw.unlink()
        assert sensor.poll(3.0) is None
        raw.write_text("-4")
        assert sensor.poll(4.0) is None
        raw.write_text("50")
        assert sensor.poll(5.0).level == 0.5
    warned = [(e["event"], e["reason"]) for e in events(logs)]
    assert warned == [
        ("sensor_read_failed", "not a non-negative integer"),
        ("sensor_read_failed", "No such file or directory"),
        ("sensor_read_failed", "not a non-negative integer"),
    ]
    assert sensor.failures == 4
    assert [e["event"] for e in logs if e["event"] == "device_recovered"] == ["device_recovered"]


def test_photosensor_params_are_checked():
    with pytest.raises(ConfigError, match="max_raw"):
        IioPhotosensor({"path": "/x"})


# -- RFID (serial-like stream) -----------------------------------------------------------

TAGS = {"0a1b2c3d4e": "broccoli", "5F6E7D8C9B": "water"}


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "ttyRFID"
    os.mkfifo(path)
    return path


def test_rfid_reads_tag_lines_from_a_fifo_without_blocking(fifo):
    reader = SerialRfid({"path": str(fifo), "tags": TAGS})
    reader.open()  # no writer yet: the open does not block
    try:
        assert reader.poll(0.0) is None
        writer = os.open(fifo, os.O_WRONLY)
        try:
            os.write(writer, b"\x020A1B2C3D4E\x03\r\n")  # STX/ETX framing, upper case
            assert reader.poll(1.0) == RfidReading(tag="broccoli", t=1.0)
            assert reader.poll(2.0) is None  # nothing new: no blocking, no report
            os.write(writer, b"0A1B2C3D4E\n5f6e")  # repeated id, then half a line
            assert reader.poll(3.0) is None
            os.write(writer, b"7d8c9b\n")
            assert reader.poll(4.0) == RfidReading(tag="water", t=4.0)
            os.write(writer, b"-\n")
            assert reader.poll(5.0) == RfidReading(tag=None, t=5.0)
        finally:
            os.close(writer)
        assert reader.poll(6.0) is None  # writer gone (EOF): still no error
    finally:
        reader.close()


def test_rfid_follows_a_growing_file_and_ignores_unknown_ids_with_a_warning(tmp_path):
    log_file = tmp_path / "rfid.log"
    log_file.write_text("")
    with capture_logs() as logs:
        reader = SerialRfid({"path": str(log_file), "tags": TAGS})
        reader.open()
        with log_file.open("a") as f:
            f.write("DEADBEEF\n")
        assert reader.poll(0.0) is None
        with log_file.open("a") as f:
            f.write("DEADBEEF\n5F6E7D8C9B\n")
        assert reader.poll(1.0) == RfidReading(tag="water", t=1.0)
        reader.close()
    assert [(e["event"], e["raw"]) for e in events(logs)] == [("rfid_unknown_tag", "DEADBEEF")]


def test_rfid_unknown_raw_reports_the_id_itself(tmp_path):
    path = tmp_path / "rfid"
    path.write_text("CAFE01\n")
    reader = SerialRfid({"path": str(path), "unknown": "raw"})
    reader.open()
    assert reader.poll(0.0).tag == "CAFE01"
    reader.close()


def test_rfid_tag_counts_as_gone_after_absent_after_seconds_without_its_id(tmp_path):
    path = tmp_path / "rfid"
    path.write_text("0A1B2C3D4E\n")
    reader = SerialRfid({"path": str(path), "tags": TAGS, "absent_after": 2.0})
    reader.open()
    assert reader.poll(0.0).tag == "broccoli"
    assert reader.poll(2.0) is None
    with path.open("a") as f:
        f.write("0A1B2C3D4E\n")  # re-sent: still there
    assert reader.poll(3.0) is None
    assert reader.poll(5.0) is None
    assert reader.poll(5.5) == RfidReading(tag=None, t=5.5)
    reader.close()


def test_rfid_missing_port_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match=f"rfid reader: no device at {tmp_path}/ttyUSB9"):
        SerialRfid({"path": str(tmp_path / "ttyUSB9")}).open()


def test_rfid_device_vanishing_warns_and_does_not_raise(tmp_path):
    path = tmp_path / "rfid"
    path.write_text("")
    with capture_logs() as logs:
        reader = SerialRfid({"path": str(path)})
        reader.open()
        os.close(reader.reader.fd)  # the device goes away under the adapter (EBADF on read)
        assert reader.poll(0.0) is None
        path.unlink()
        assert reader.poll(1.0) is None  # re-open fails: missing
        reader.close()
    assert [e["event"] for e in events(logs)] == ["sensor_read_failed", "sensor_read_failed"]
    assert reader.failures == 2


# -- camera (face detector's JSON-lines feed) --------------------------------------------


def write_lines(path, *objs):
    with path.open("a") as f:
        for obj in objs:
            f.write((obj if isinstance(obj, str) else json.dumps(obj)) + "\n")


def test_camera_reports_presence_changes_from_the_feed(tmp_path):
    feed = tmp_path / "faces.jsonl"
    feed.write_text("")
    camera = FaceFeedCamera({"path": str(feed)})
    camera.open()
    assert camera.poll(0.0) is None  # nothing heard yet
    write_lines(feed, {"present": True, "user_id": "ana"})
    assert camera.poll(1.0) == CameraReading(user_present=True, user_id="ana", t=1.0)
    write_lines(feed, {"present": True, "user_id": "ana"})
    assert camera.poll(2.0) is None
    write_lines(feed, {"present": True, "user_id": "luis"}, {"present": False})  # last line wins
    assert camera.poll(3.0) == CameraReading(user_present=False, user_id=None, t=3.0)
    write_lines(feed, {"present": True})
    assert camera.poll(4.0) == CameraReading(user_present=True, user_id=None, t=4.0)
    camera.close()


def test_camera_skips_garbage_lines_with_one_warning(tmp_path):
    feed = tmp_path / "faces.jsonl"
    feed.write_text("")
    with capture_logs() as logs:
        camera = FaceFeedCamera({"path": str(feed)})
        camera.open()
        write_lines(
            feed, "not json", {"present": "yes"}, {"user_id": "ana"}, [1, 2], {"present": True, "user_id": "Not A Name"}
        )
        assert camera.poll(0.0) is None
        write_lines(feed, {"present": True, "user_id": "ana"})
        assert camera.poll(1.0).user_id == "ana"
        camera.close()
    assert [(e["event"], e["reason"]) for e in events(logs)] == [("sensor_read_failed", "invalid feed line")]
    assert camera.failures == 5


def test_camera_silent_feed_means_nobody_after_stale_after(tmp_path):
    feed = tmp_path / "faces.jsonl"
    write_lines(feed, {"present": True, "user_id": "ana"})
    camera = FaceFeedCamera({"path": str(feed), "stale_after": 5.0})
    camera.open()
    assert camera.poll(0.0).user_present is True
    assert camera.poll(5.0) is None
    assert camera.poll(6.0) == CameraReading(user_present=False, t=6.0)
    camera.close()


# -- touch (evdev) -----------------------------------------------------------------------


def ev(type_, code, value, sec=0):
    return EVENT.pack(sec, 0, type_, code, value)


def test_input_event_struct_is_the_kernels():
    assert EVENT.size == 24  # struct input_event on 64-bit Linux


def test_touch_key_press_is_one_caress_and_pressure_stroke_one_hit(tmp_path):
    dev = tmp_path / "event3"
    dev.write_bytes(b"")
    touch = EvdevTouch(
        {
            "path": str(dev),
            "keys": {BTN_TOUCH: "caress"},
            "axes": {ABS_PRESSURE: "hit"},
            "scale": 0.5,
            "threshold": 10,
            "user_id": "ana",
        }
    )
    touch.open()
    stream = (
        ev(EV_KEY, BTN_TOUCH, 1)
        + ev(EV_SYN, 0, 0)
        + ev(EV_KEY, BTN_TOUCH, 2)  # press, repeat
        + ev(EV_KEY, BTN_TOUCH, 0)
        + ev(EV_SYN, 0, 0)  # release
        + ev(EV_ABS, ABS_PRESSURE, 5)  # below threshold: nothing
        + ev(EV_ABS, ABS_PRESSURE, 40)
        + ev(EV_ABS, ABS_PRESSURE, 120)
        + ev(EV_ABS, ABS_PRESSURE, 60)
        + ev(EV_ABS, ABS_PRESSURE, 0)  # stroke ends: peak 120
        + ev(EV_KEY, 331, 1)
        + ev(EV_ABS, 0, 500)
    )  # unmapped codes
    with dev.open("ab") as f:
        f.write(stream[:30])  # a partial struct first
    first = touch.poll(1.0)
    assert (first.gesture, first.intensity, first.user_id, first.t) == ("caress", 0.5, "ana", 1.0)
    assert touch.poll(1.0) is None
    with dev.open("ab") as f:
        f.write(stream[30:])
    second = touch.poll(2.0)
    assert (second.gesture, second.intensity) == ("hit", 60.0)
    assert touch.poll(2.0) is None
    touch.close()


def test_touch_intensity_is_clamped_and_several_touches_queue(tmp_path):
    dev = tmp_path / "event0"
    dev.write_bytes(
        ev(EV_ABS, ABS_PRESSURE, 1000)
        + ev(EV_ABS, ABS_PRESSURE, 0)
        + ev(EV_KEY, BTN_TOUCH, 1)
        + ev(EV_KEY, BTN_TOUCH, 0)
        + ev(EV_KEY, BTN_TOUCH, 1)
    )
    touch = EvdevTouch({"path": str(dev), "keys": {BTN_TOUCH: "caress"}, "axes": {ABS_PRESSURE: "hit"}})
    touch.open()
    got = [(r.gesture, r.intensity) for r in iter(lambda: touch.poll(0.0), None)]
    assert got == [("hit", 100.0), ("caress", 1.0), ("caress", 1.0)]
    touch.close()


def test_touch_needs_a_mapping_and_an_existing_device(tmp_path):
    with pytest.raises(ConfigError, match="map at least one code"):
        EvdevTouch({"path": "/dev/input/event0"})
    with pytest.raises(ConfigError, match="invalid adapter_params: keys.330"):
        EvdevTouch({"path": "/dev/input/event0", "keys": {330: "tickle"}})
    with pytest.raises(ConfigError, match=f"touch \\(evdev\\): no device at {tmp_path}/event7"):
        EvdevTouch({"path": str(tmp_path / "event7"), "keys": {330: "caress"}}).open()
