"""Checkpoints that cannot be poisoned or lost: finite saves, rotation, fallback, stale temps."""

import numpy as np
import pytest

from minibus.errors import ModelFileError
from minibus.model import persistence
from minibus.model.config import load_model_config
from minibus.model.dopamine import DopamineEngine


def engine(value: float) -> DopamineEngine:
    eng = DopamineEngine(load_model_config())
    eng.w[:] = value
    return eng


def test_non_finite_weights_are_never_saved(tmp_path):
    path = persistence.save(tmp_path / "d.npz", engine(1.0))
    bad = engine(1.0)
    bad.w[0, 0, :30] = np.inf
    with pytest.raises(ModelFileError, match="30 non-finite"):
        persistence.save(path, bad, keep=3)
    fresh = engine(0.0)
    persistence.load_into(path, fresh)
    assert (fresh.w == 1.0).all()  # the previous checkpoint is intact


def test_rotation_keeps_the_last_n_good_checkpoints(tmp_path):
    path = tmp_path / "d.npz"
    for value in (1.0, 2.0, 3.0, 4.0):
        persistence.save(path, engine(value), keep=3)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["d.1.npz", "d.2.npz", "d.npz"]
    got = []
    for p in persistence.rotated(path, 3):
        eng = engine(0.0)
        persistence.load_into(p, eng)
        got.append(float(eng.w.flat[0]))
    assert got == [4.0, 3.0, 2.0]


def test_a_corrupt_or_non_finite_newest_falls_back_to_the_previous(tmp_path):
    path = tmp_path / "d.npz"
    for value in (1.0, 2.0):
        persistence.save(path, engine(value), keep=3)
    path.write_bytes(b"torn write")
    eng = engine(0.0)
    used, skipped = persistence.load_latest(path, eng, keep=3)
    assert used == tmp_path / "d.1.npz" and float(eng.w.flat[0]) == 1.0
    assert [p for p, _ in skipped] == [path] and "corrupt" in skipped[0][1]
    # a non-finite file (written by an older minibus) is skipped the same way
    arrays = dict(np.load(tmp_path / "d.1.npz"))
    arrays["w"] = np.full_like(arrays["w"], np.inf)
    np.savez(path, **arrays)
    used, skipped = persistence.load_latest(path, engine(0.0), keep=3)
    assert used == tmp_path / "d.1.npz" and "non-finite" in skipped[0][1]


def test_no_good_checkpoint_is_a_clear_error_and_none_is_a_fresh_start(tmp_path):
    path = tmp_path / "d.npz"
    assert persistence.load_latest(path, engine(0.0), keep=3) == (None, [])
    path.write_bytes(b"junk")
    with pytest.raises(ModelFileError, match="d.npz is corrupt"):
        persistence.load_latest(path, engine(0.0), keep=3)


def test_stale_temp_files_of_killed_saves_are_cleaned(tmp_path):
    path = persistence.save(tmp_path / "d.npz", engine(1.0))
    stale = tmp_path / ".d.npz.abc123.tmp"
    stale.write_bytes(b"half a save")
    other = tmp_path / "notes.txt"
    other.write_text("kept")
    assert persistence.clean_stale(path) == [stale]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.npz", "notes.txt"]
