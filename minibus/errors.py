"""Errors a user can cause. The CLI prints them as one line and exits non-zero.

:func:`format_validation_error` is the one formatter of a pydantic ``ValidationError``
for a user: every problem as ``dotted.key: message`` on one line (``; `` between them),
a process of the robot config named by its ``name`` rather than its index.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pydantic import ValidationError


class UserError(Exception):
    """A mistake in input, configuration or environment that the user can fix.

    The CLI catches it, prints ``minibus: error: <message>`` on stderr and exits with
    status 2; no traceback is shown.
    """


class ConfigError(UserError):
    """An invalid or unreadable configuration file or override."""


class ModelFileError(UserError):
    """A model (.npz) file that is missing, corrupt, or made for another robot."""


def format_validation_error(exc: ValidationError, raw: Any = None, first: bool = False) -> str:
    """One line for a pydantic ``ValidationError``: ``key: message`` per problem (only the
    message when it is about the whole model; only the first problem with ``first``); with the config mapping ``raw``, ``processes.<i>`` becomes
    ``processes.<name>``."""
    parts: list[str] = []
    for err in exc.errors(include_url=False):
        loc = list(err["loc"])
        if len(loc) >= 2 and loc[0] == "processes" and isinstance(loc[1], int) and raw:
            try:
                loc[1] = raw["processes"][loc[1]].get("name", loc[1])
            except (KeyError, IndexError, TypeError, AttributeError):
                pass
        key = ".".join(str(x) for x in loc)
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        parts.append(f"{key}: {msg}" if key else msg)
        if first:
            break
    return "; ".join(parts)
