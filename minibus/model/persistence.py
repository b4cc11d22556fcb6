"""Saving and loading learned knowledge as ``.npz`` (docs/model.md §9).

The file holds every channel's gain vector ``w`` (``(2**n, A, K)``), the delay statistics,
the process/deficit/stimulus/action names in model order, the dopamine parameters (JSON)
and a format version; nothing is pickled. :func:`save` is atomic (a temporary file in the
same directory, fsync'ed, ``os.replace``, the directory fsync'ed): a crash leaves the old
model or the new one. ``keep=N`` keeps ``N - 1`` older checkpoints (``<stem>.1.npz``, ...;
the newest is hard-linked into ``.1`` before it is replaced); weights that are not all
finite are never saved. :func:`load` refuses another robot's or a corrupt file,
:func:`load_latest` reads the newest good file and says which it skipped,
:func:`clean_stale` removes what a killed save left behind.

Every problem with a file is a :class:`minibus.errors.ModelFileError` with one clear line.
The API is listed in :func:`save`'s docstring.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from minibus.errors import ModelFileError
from minibus.model.config import ModelConfig
from minibus.model.dopamine import DopamineEngine

FORMAT_VERSION = 1
FORMAT_NAME = "minibus-dopamine-model"
_NAME_FIELDS = ("processes", "deficits", "stimuli", "actions")


@dataclass(frozen=True)
class Knowledge:
    w: np.ndarray
    delay_mean: np.ndarray
    delay_count: np.ndarray
    names: dict[str, list[str]]
    params: dict[str, Any]


def _names(config: ModelConfig) -> dict[str, list[str]]:
    return {
        "processes": config.process_names,
        "deficits": config.deficit_names,
        "stimuli": config.stimulus_names,
        "actions": config.action_names,
    }


def rotated(path: str | Path, keep: int) -> list[Path]:
    """``path`` and the names of its ``keep - 1`` older checkpoints, newest first."""
    path = Path(path)
    return [path] + [path.with_name(f"{path.stem}.{i}{path.suffix}") for i in range(1, keep)]


def clean_stale(path: str | Path) -> list[Path]:
    """Remove the temporary files of saves of ``path`` that never finished; return them."""
    path = Path(path)
    removed = []
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        try:
            tmp.unlink()
            removed.append(tmp)
        except OSError:
            pass
    return removed


def save(path: str | Path, engine: DopamineEngine, keep: int = 1, durable: bool = True) -> Path:
    """Write the engine's knowledge to ``path`` atomically, keeping ``keep - 1`` older ones.

    ``durable=False`` skips the ``fsync``s (still atomic against a crash of the process,
    not of the machine): for a temporary state directory that is deleted when its run
    ends (``minibus up --sim`` without ``--state``), where nothing is meant to outlive it.

    Public API::

        save(path, engine, keep=1) -> Path        # refuses non-finite weights
        load_latest(path, engine, keep) -> (Path | None, [(Path, reason), ...])
        clean_stale(path) -> [Path, ...]
        rotated(path, keep) -> [Path, ...]
        load(path, config) -> Knowledge          # refuses other robots' files, corrupt files
        load_into(path, engine) -> Knowledge     # load and install into a DopamineEngine
        Knowledge(w, delay_mean, delay_count, names, params)
        FORMAT_VERSION

    Every problem with a file is a :class:`minibus.errors.ModelFileError` with one clear line.
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    bad = int((~np.isfinite(engine.w)).sum() + (~np.isfinite(engine.delay_mean)).sum())
    if bad:
        raise ModelFileError(
            f"refusing to save model {path}: {bad} non-finite values (the previous checkpoint is kept)"
        )
    if not directory.is_dir():
        raise ModelFileError(f"cannot save model {path}: directory {directory} does not exist")
    arrays = {
        "format": np.array(FORMAT_NAME),
        "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
        "w": engine.w,
        "delay_mean": engine.delay_mean,
        "delay_count": engine.delay_count,
        "params": np.array(json.dumps(engine.params.model_dump(by_alias=True), sort_keys=True)),
    }
    for key, names in _names(engine.config).items():
        arrays[key] = np.array(names, dtype=np.str_)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, allow_pickle=True, **arrays)  # numpy's default, named: else mypy matches **arrays to it
            fh.flush()
            if durable:
                os.fsync(fh.fileno())
        rotations = rotated(path, keep)
        if keep > 1 and path.exists():
            for older, newer in zip(reversed(rotations[1:]), reversed(rotations[:-1])):
                if newer.exists() and newer != path:
                    os.replace(newer, older)
            if rotations[1].exists():
                os.unlink(rotations[1])
            os.link(path, rotations[1])  # the newest is also the one before until it is replaced
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise ModelFileError(f"cannot save model {path}: {exc.strerror or exc}") from None
        raise
    if not durable:
        return path
    try:
        dfd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:  # some filesystems cannot fsync a directory
        pass
    return path


def load(path: str | Path, config: ModelConfig) -> Knowledge:
    """Read a model file and check it was made for ``config``'s processes."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"model file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        raise ModelFileError(f"model file {path} is corrupt or not a model: {exc}") from None
    if str(data.get("format", "")) != FORMAT_NAME:
        raise ModelFileError(f"{path} is not a minibus model file")
    version = int(data.get("format_version", -1))
    if version != FORMAT_VERSION:
        raise ModelFileError(f"{path} has model format version {version}; this minibus reads {FORMAT_VERSION}")
    missing = [k for k in ("w", "delay_mean", "delay_count", "params", *_NAME_FIELDS) if k not in data]
    if missing:
        raise ModelFileError(f"model file {path} is incomplete (missing {', '.join(missing)})")
    names = {k: [str(x) for x in data[k].tolist()] for k in _NAME_FIELDS}
    expected = _names(config)
    for key in _NAME_FIELDS:
        if names[key] != expected[key]:
            raise ModelFileError(
                f"{path} was made for {key} [{', '.join(names[key])}], this robot has [{', '.join(expected[key])}]"
            )
    n, K = config.n, config.dopamine.n_micro
    w = data["w"]
    if w.shape != (2**n, n, K):
        raise ModelFileError(
            f"{path} has gain vectors of shape {w.shape}, this config needs {(2**n, n, K)} (micro_t/horizon differ?)"
        )
    if data["delay_mean"].shape != (2**n, n) or data["delay_count"].shape != (2**n, n):
        raise ModelFileError(f"model file {path} has delay statistics of the wrong shape")
    if not (np.isfinite(w).all() and np.isfinite(data["delay_mean"]).all()):
        raise ModelFileError(f"model file {path} holds non-finite values")
    try:
        params = json.loads(str(data["params"]))
    except ValueError:
        raise ModelFileError(f"model file {path} has unreadable parameters") from None
    return Knowledge(
        w=w.astype(float),
        delay_mean=data["delay_mean"].astype(float),
        delay_count=data["delay_count"].astype(np.int64),
        names=names,
        params=params,
    )


def load_latest(path: str | Path, engine: DopamineEngine, keep: int) -> tuple[Path | None, list[tuple[Path, str]]]:
    """Install the newest good checkpoint of ``path`` (or its rotations) into ``engine``.

    Returns the file loaded (``None`` when there is none at all) and the newer files it
    skipped, each with why. If files exist but none is good, the newest one's error is
    raised.
    """
    skipped: list[tuple[Path, str]] = []
    first: ModelFileError | None = None
    for candidate in rotated(path, keep):
        if not candidate.exists():
            continue
        try:
            load_into(candidate, engine)
            return candidate, skipped
        except ModelFileError as exc:
            first = first or exc
            skipped.append((candidate, str(exc)))
    if first is not None:
        raise first
    return None, skipped


def load_into(path: str | Path, engine: DopamineEngine) -> Knowledge:
    kn = load(path, engine.config)
    engine.set_knowledge(kn.w, kn.delay_mean, kn.delay_count)
    return kn
