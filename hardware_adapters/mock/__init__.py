"""Mock adapters: sensors driven by ``inject`` (messages on ``mock/<kind>``) or a scenario,
and actuators that record and log every command. See :mod:`hardware_adapters.base`."""
