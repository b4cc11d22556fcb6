"""Mock touch: see :mod:`hardware_adapters.mock.sensors`."""

from hardware_adapters.mock.sensors import MockSensor


class MockTouch(MockSensor):
    """Reports every touch it is told, in order (``mock/touch`` messages or a scenario)."""

    kind = "touch"
    every_reading = True
