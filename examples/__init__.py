"""Runnable examples of extending Minibus from outside ``minibus/`` (see README.md here)."""
