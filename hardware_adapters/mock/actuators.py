"""Mock actuators: record every command in ``history`` and log it (``actuator_command``)."""

from __future__ import annotations

from hardware_adapters.base import ActuatorAdapter
from minibus.bus.schemas import ActuatorCommand


class MockActuator(ActuatorAdapter):
    """Records and logs every command; drives nothing."""

    def apply(self, command: ActuatorCommand) -> None:
        self.history.append(command)
        self.log.info(
            "actuator_command",
            kind=command.kind,
            command=command.command,
            params=dict(command.params),
            expression=command.expression,
            t=command.t,
        )


class MockLeds(MockActuator):
    kind = "leds"


class MockEyes(MockActuator):
    kind = "eyes"


class MockSpeaker(MockActuator):
    kind = "speaker"


class MockMotors(MockActuator):
    kind = "motors"
