"""Where Minibus finds its files: ``config/...`` of the working directory first, then of
the source tree (an editable install), so a checkout, a Docker image (WORKDIR with
``config/``) and tests all resolve the same relative paths. No bus import: the model and
the experiments use it too."""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


def resolve(path: str | Path) -> Path:
    """An absolute path as is; a relative one under the working directory if it exists
    there, else under the source tree."""
    path = Path(path)
    if path.is_absolute():
        return path
    local = Path.cwd() / path
    return local if local.exists() else REPO_ROOT / path


def config_file(name: str = "robot.yaml") -> Path:
    """``config/<name>`` (see :func:`resolve`)."""
    return resolve(Path("config") / name)
