"""Real adapters over standard Linux interfaces (sysfs/IIO, serial ttys, evdev, files).

Each is tested against file- or FIFO-backed devices the test creates. Nothing here needs
a driver or library beyond the Python standard library.
"""
