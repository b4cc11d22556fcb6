"""Serial ttys through pyserial: speed and raw mode set by the adapter, one process per port.

A pseudo-terminal stands for the USB-serial device: the test holds the master side (the
microcontroller or the RFID reader), the adapter opens the slave (``/dev/pts/N``).
Seen before: a tty was only put in raw mode; its speed had to be set beforehand with
``stty`` (there was no ``baudrate`` param), and two processes could share one port.
"""

import os
import termios

import pytest

from hardware_adapters.real.lines import SerialEyes
from hardware_adapters.real.rfid import SerialRfid
from minibus.bus.schemas import ActuatorCommand
from minibus.testing import poll_until


@pytest.fixture
def pty():
    master, slave = os.openpty()
    yield master, os.ttyname(slave), slave
    os.close(master)
    os.close(slave)


def _read(master: int) -> bytes:
    """What the adapter wrote to the tty, once something has come (bounded)."""
    os.set_blocking(master, False)
    got = []

    def some() -> bool:
        try:
            got.append(os.read(master, 4096))
        except BlockingIOError:
            return False
        return True

    poll_until(some, 2.0, "a line on the tty", interval=0.01)
    return got[0]


def test_rfid_on_a_tty_is_opened_raw_at_its_baudrate_and_reads_framed_tags(pty):
    master, name, slave = pty
    rfid = SerialRfid({"path": name, "baudrate": 19200, "tags": {"0A1B2C": "broccoli"}})
    rfid.open()
    try:
        attrs = termios.tcgetattr(slave)
        assert attrs[4] == attrs[5] == termios.B19200  # input and output speed
        assert not attrs[3] & (termios.ICANON | termios.ECHO)  # raw: no line editing, no echo
        assert rfid.poll(0.0) is None  # nothing yet, and it did not block
        os.write(master, b"\x020a1b2c\x03\r\n")
        reading = poll_until(lambda: rfid.poll(1.0), 2.0, "the tag read from the tty", interval=0.01)
        assert reading.tag == "broccoli"
    finally:
        rfid.close()


def test_eyes_on_a_tty_write_raw_lines_at_their_baudrate(pty):
    master, name, slave = pty
    eyes = SerialEyes({"path": name, "baudrate": 115200, "format": "text", "template": "EYES {command}"})
    eyes.open()
    try:
        assert termios.tcgetattr(slave)[4] == termios.B115200
        eyes.apply(ActuatorCommand(kind="eyes", command="blink", t=0.0))
        assert _read(master) == b"EYES blink\n"  # raw output: no \r added by the line discipline
    finally:
        eyes.close()


def test_a_tty_held_by_one_adapter_cannot_be_opened_by_another(pty):
    _master, name, _slave = pty
    first = SerialRfid({"path": name})
    first.open()
    try:
        with pytest.raises(OSError, match="exclusive|lock|Resource temporarily unavailable|busy"):
            SerialRfid({"path": name}).open()
    finally:
        first.close()
    again = SerialRfid({"path": name})
    again.open()  # released with the first one's close
    again.close()


def test_baudrate_is_a_param_of_every_serial_adapter_and_must_be_positive():
    assert SerialRfid({"path": "/dev/ttyUSB0", "baudrate": 115200}).params.baudrate == 115200
    assert SerialEyes({"path": "/dev/ttyACM0"}).params.baudrate == 9600  # the common default
    with pytest.raises(Exception, match="greater than 0"):
        SerialRfid({"path": "/dev/ttyUSB0", "baudrate": 0})
