"""Mock photosensor: see :mod:`hardware_adapters.mock.sensors`."""

from hardware_adapters.mock.sensors import MockSensor


class MockPhotosensor(MockSensor):
    """Reports the photosensor readings it is told (``mock/photosensor`` messages or a scenario)."""

    kind = "photosensor"
