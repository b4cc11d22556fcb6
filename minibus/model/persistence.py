"""Saving and loading learned knowledge as ``.npz`` (docs/model.md §9).

The file holds every channel's gain vector ``w`` (``(2**n, A, K)``), the delay statistics,
the process/deficit/stimulus/action names in model order, the dopamine parameters (JSON)
and a format version. Nothing is pickled. Saving is atomic: the data goes to a temporary
file in the same directory, is fsync'ed, and replaces the target with ``os.replace`` (then
the directory is fsync'ed), so a crash leaves either the old model or the new one.

Public API::

    save(path, engine) -> Path
    load(path, config) -> Knowledge          # refuses other robots' files, corrupt files
    load_into(path, engine) -> Knowledge     # load and install into a DopamineEngine
    Knowledge(w, delay_mean, delay_count, names, params)
    FORMAT_VERSION

Every problem with a file is a :class:`minibus.errors.ModelFileError` with one clear line.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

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
    params: dict


def _names(config: ModelConfig) -> dict[str, list[str]]:
    return {
        "processes": config.process_names,
        "deficits": config.deficit_names,
        "stimuli": config.stimulus_names,
        "actions": config.action_names,
    }


def save(path: str | Path, engine: DopamineEngine) -> Path:
    """Write the engine's knowledge to ``path`` atomically."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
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
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise ModelFileError(f"cannot save model {path}: {exc.strerror or exc}") from None
        raise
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
        raise ModelFileError(
            f"{path} has model format version {version}; this minibus reads {FORMAT_VERSION}"
        )
    missing = [k for k in ("w", "delay_mean", "delay_count", "params", *_NAME_FIELDS) if k not in data]
    if missing:
        raise ModelFileError(f"model file {path} is incomplete (missing {', '.join(missing)})")
    names = {k: [str(x) for x in data[k].tolist()] for k in _NAME_FIELDS}
    expected = _names(config)
    for key in _NAME_FIELDS:
        if names[key] != expected[key]:
            raise ModelFileError(
                f"{path} was made for {key} [{', '.join(names[key])}], "
                f"this robot has [{', '.join(expected[key])}]"
            )
    n, K = config.n, config.dopamine.n_micro
    w = data["w"]
    if w.shape != (2**n, n, K):
        raise ModelFileError(
            f"{path} has gain vectors of shape {w.shape}, this config needs {(2**n, n, K)} "
            f"(micro_t/horizon differ?)"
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


def load_into(path: str | Path, engine: DopamineEngine) -> Knowledge:
    kn = load(path, engine.config)
    engine.set_knowledge(kn.w, kn.delay_mean, kn.delay_count)
    return kn
