"""Mock camera: see :mod:`hardware_adapters.mock.sensors`."""

from hardware_adapters.mock.sensors import MockSensor


class MockCamera(MockSensor):
    """Reports the camera readings it is told (``mock/camera`` messages or a scenario)."""

    kind = "camera"
