"""Errors a user can cause. The CLI prints them as one line and exits non-zero."""


class UserError(Exception):
    """A mistake in input, configuration or environment that the user can fix.

    The CLI catches it, prints ``minibus: error: <message>`` on stderr and exits with
    status 2; no traceback is shown.
    """


class ConfigError(UserError):
    """An invalid or unreadable configuration file or override."""


class ModelFileError(UserError):
    """A model (.npz) file that is missing, corrupt, or made for another robot."""
