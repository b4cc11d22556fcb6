"""Mock rfid: see :mod:`hardware_adapters.mock.sensors`."""

from hardware_adapters.mock.sensors import MockSensor


class MockRfid(MockSensor):
    """Reports the rfid readings it is told (``mock/rfid`` messages or a scenario)."""

    kind = "rfid"
