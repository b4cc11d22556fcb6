"""The robot's configuration: the runtime sections, the whole typed robot spec, devices, paths."""
