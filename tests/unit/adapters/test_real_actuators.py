"""Real actuator adapters against a sysfs-like LED tree, files and FIFOs, and a command
the test runs (the Python interpreter) in place of a sound player."""

import json
import os
import sys
import time

import pytest
from structlog.testing import capture_logs

from hardware_adapters.real.leds import SysfsLeds
from hardware_adapters.real.lines import SerialEyes, SerialMotors
from hardware_adapters.real.speaker import CommandSpeaker
from minibus.bus.schemas import ActuatorCommand
from minibus.errors import ConfigError
from minibus.testing import poll_until


def cmd(kind, command, **params):
    return ActuatorCommand(kind=kind, command=command, params=params)


def warnings(logs):
    return [e["event"] for e in logs if e["log_level"] == "warning"]


# -- LEDs (sysfs) ------------------------------------------------------------------------


@pytest.fixture
def leds_root(tmp_path):
    for name, top in [("mini:red:cheeks", "255"), ("mini:heart", "1")]:
        (tmp_path / name).mkdir()
        (tmp_path / name / "brightness").write_text("0\n")
        (tmp_path / name / "max_brightness").write_text(top + "\n")
    return tmp_path


def brightness(root, name):
    return (root / name / "brightness").read_text().strip()


def test_leds_write_scaled_brightness_to_each_sysfs_file(leds_root):
    leds = SysfsLeds({"root": str(leds_root), "leds": {"cheeks": "mini:red:cheeks", "heart": "mini:heart"}})
    leds.open()
    leds.apply(cmd("leds", "on"))
    assert (brightness(leds_root, "mini:red:cheeks"), brightness(leds_root, "mini:heart")) == ("255", "1")
    leds.apply(cmd("leds", "set", led="cheeks", brightness=0.5))
    assert (brightness(leds_root, "mini:red:cheeks"), brightness(leds_root, "mini:heart")) == ("128", "1")
    leds.apply(cmd("leds", "off", led="heart"))
    assert (brightness(leds_root, "mini:red:cheeks"), brightness(leds_root, "mini:heart")) == ("128", "0")
    assert [c.command for c in leds.history] == ["on", "set", "off"]
    leds.close()


def test_leds_unsupported_commands_warn_and_write_nothing(leds_root):
    with capture_logs() as logs:
        leds = SysfsLeds({"root": str(leds_root), "leds": {"cheeks": "mini:red:cheeks"}})
        leds.open()
        leds.apply(cmd("leds", "blink"))
        leds.apply(cmd("leds", "set"))  # no brightness
        leds.apply(cmd("leds", "set", brightness=3))
        leds.apply(cmd("leds", "on", led="nose"))
    assert warnings(logs) == ["actuator_command_unsupported"] * 4
    assert brightness(leds_root, "mini:red:cheeks") == "0"
    assert len(leds.history) == 4


def test_leds_missing_led_is_a_config_error_and_a_failed_write_a_warning(leds_root):
    with pytest.raises(ConfigError, match=f"LED 'nose': no device at {leds_root}/mini:nose/brightness"):
        SysfsLeds({"root": str(leds_root), "leds": {"nose": "mini:nose"}}).open()
    with capture_logs() as logs:
        leds = SysfsLeds({"root": str(leds_root), "leds": {"cheeks": "mini:red:cheeks"}, "max_brightness": 10})
        leds.open()
        os.rename(leds_root / "mini:red:cheeks", leds_root / "gone")
        leds.apply(cmd("leds", "on"))  # the LED went away (unplugged, driver unloaded)
    assert warnings(logs) == ["actuator_write_failed"] and leds.failures == 1


# -- speaker -----------------------------------------------------------------------------


def test_speaker_without_command_or_file_only_logs(tmp_path):
    with capture_logs() as logs:
        speaker = CommandSpeaker()
        speaker.open()
        speaker.apply(cmd("speaker", "say", text="hola"))
        speaker.close()
    assert [(e["event"], e["command"], e["params"]) for e in logs if e["event"] == "speaker_noop"] == [
        ("speaker_noop", "say", {"text": "hola"})
    ]


def test_speaker_appends_each_command_to_a_file(tmp_path):
    out = tmp_path / "speaker.jsonl"
    speaker = CommandSpeaker({"file": str(out)})
    speaker.open()
    speaker.apply(cmd("speaker", "play", sound="beep"))
    speaker.apply(cmd("speaker", "say", text="¡hola!"))
    speaker.close()
    rows = [json.loads(line) for line in out.read_text(encoding="utf-8").splitlines()]
    assert [(r["command"], r["params"]) for r in rows] == [("play", {"sound": "beep"}), ("say", {"text": "¡hola!"})]


def test_speaker_runs_the_command_template_without_a_shell(tmp_path):
    out = tmp_path / "said.txt"
    script = "import sys; open(sys.argv[1], 'a').write(sys.argv[2] + '|' + sys.argv[3] + '\\n')"
    speaker = CommandSpeaker({"command": [sys.executable, "-c", script, str(out), "{command}", "{text}"]})
    speaker.open()
    speaker.apply(cmd("speaker", "say", text="hola; rm -rf /"))  # one argument, never a shell
    poll_until(lambda: speaker.running[0][1].poll() is not None, 5, "the speaker command to end", interval=0.01)
    speaker.close()
    assert out.read_text() == "say|hola; rm -rf /\n"


def test_speaker_template_missing_a_param_warns_and_missing_program_is_a_config_error(tmp_path):
    with capture_logs() as logs:
        speaker = CommandSpeaker({"command": [sys.executable, "{text}"]})
        speaker.open()
        speaker.apply(cmd("speaker", "play", sound="beep"))
        speaker.close()
    assert warnings(logs) == ["actuator_command_unsupported"] and speaker.running == []
    with pytest.raises(ConfigError, match="command 'no-such-player-xyz' not found"):
        CommandSpeaker({"command": ["no-such-player-xyz"]}).open()


def test_speaker_kills_a_command_that_outlives_its_timeout():
    speaker = CommandSpeaker({"command": [sys.executable, "-c", "import time; time.sleep(30)"], "timeout": 0.05})
    speaker.open()
    speaker.apply(cmd("speaker", "play"))
    proc = speaker.running[0][1]
    time.sleep(0.1)  # past its 0.05 s timeout: what is under test
    with capture_logs() as logs:
        speaker.apply(cmd("speaker", "play"))
    assert proc.returncode is not None and "speaker_command_killed" in warnings(logs)
    speaker.close()
    assert speaker.running == []


# -- eyes and motors (line sinks) ------------------------------------------------------


def test_eyes_write_one_json_line_per_command_to_a_file(tmp_path):
    port = tmp_path / "ttyEYES"
    port.write_text("")
    eyes = SerialEyes({"path": str(port)})
    eyes.open()
    eyes.apply(ActuatorCommand(kind="eyes", command="look", params={"x": 0.5}, expression="play", t=3.0))
    eyes.apply(cmd("eyes", "blink"))
    eyes.close()
    rows = [json.loads(line) for line in port.read_text().splitlines()]
    assert rows == [
        {"command": "look", "params": {"x": 0.5}, "expression": "play", "t": 3.0},
        {"command": "blink", "params": {}, "expression": None, "t": 0.0},
    ]


def test_motors_write_text_lines_to_a_fifo_read_by_a_controller(tmp_path):
    fifo = tmp_path / "ttyMOTORS"
    os.mkfifo(fifo)
    motors = SerialMotors({"path": str(fifo), "format": "text", "template": "M {command} {speed}"})
    motors.open()  # no reader yet: does not fail
    reader = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
    try:
        motors.apply(cmd("motors", "nod", speed=2))
        motors.apply(cmd("motors", "shake", speed=0.5))
        assert os.read(reader, 4096) == b"M nod 2\nM shake 0.5\n"
        with capture_logs() as logs:
            motors.apply(cmd("motors", "nod"))  # the template needs {speed}
        assert warnings(logs) == ["actuator_command_unsupported"]
    finally:
        os.close(reader)
        motors.close()


def test_line_sink_full_fifo_drops_lines_with_a_warning_and_missing_port_is_a_config_error(tmp_path):
    fifo = tmp_path / "ttyEYES"
    os.mkfifo(fifo)
    with capture_logs() as logs:
        eyes = SerialEyes({"path": str(fifo), "format": "text", "template": "{command}" + "x" * 1000})
        eyes.open()
        for _ in range(200):  # > 64 KiB, nobody reading
            eyes.apply(cmd("eyes", "look"))
        eyes.close()
    assert warnings(logs) == ["actuator_write_failed"]
    assert eyes.failures > 0 and len(eyes.history) == 200
    with pytest.raises(ConfigError, match=f"eyes sink: no device at {tmp_path}/ttyACM0"):
        SerialEyes({"path": str(tmp_path / "ttyACM0")}).open()
