"""Model files (docs/model.md §9): round trips, atomic saves and clear refusals."""

import json
import os

import numpy as np
import pytest
import yaml

from minibus.errors import ModelFileError
from minibus.model import persistence
from minibus.model.config import DEFAULT_CONFIG_PATH, load_model_config, load_yaml
from minibus.model.dopamine import DopamineEngine


@pytest.fixture
def trained():
    eng = DopamineEngine(load_model_config())
    rng = np.random.default_rng(0)
    eng.w[:] = rng.normal(size=eng.w.shape)
    eng.delay_mean[:] = rng.uniform(0, 300, eng.delay_mean.shape)
    eng.delay_count[:] = rng.integers(0, 50, eng.delay_count.shape)
    return eng


def test_round_trip(tmp_path, trained):
    path = persistence.save(tmp_path / "mini.npz", trained)
    fresh = DopamineEngine(load_model_config())
    kn = persistence.load_into(path, fresh)
    assert np.array_equal(fresh.w, trained.w)
    assert np.array_equal(fresh.delay_mean, trained.delay_mean)
    assert np.array_equal(fresh.delay_count, trained.delay_count)
    assert kn.names["actions"] == ["sleep", "eat", "drink", "play"]
    assert kn.params["micro_t"] == 20.0 and kn.params["lambda"] == 0.75
    assert os.listdir(tmp_path) == ["mini.npz"]  # no temporary file left


def test_loaded_weights_drive_a_bound_slot(tmp_path, trained):
    path = persistence.save(tmp_path / "m.npz", trained)
    eng = DopamineEngine(load_model_config())
    eng.step(np.array([0, 1, 0, 0], bool), np.array([0, 50.0, 0, 0]))  # binds eat
    persistence.load_into(path, eng)
    eng.learning = False
    tel = eng.step(np.array([0, 1, 0, 0], bool), np.array([0, 50.0, 0, 0]))
    assert tel.V[1] == trained.w[2, 1, 0]


def test_overwrite_is_atomic_when_the_write_fails(tmp_path, trained, monkeypatch):
    path = persistence.save(tmp_path / "m.npz", trained)
    before = path.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(ModelFileError, match="disk full"):
        persistence.save(path, trained)
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["m.npz"]


def test_missing_file(tmp_path):
    with pytest.raises(ModelFileError, match="does not exist"):
        persistence.load(tmp_path / "none.npz", load_model_config())


def test_corrupt_file(tmp_path, trained):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip at all")
    with pytest.raises(ModelFileError, match="corrupt"):
        persistence.load(bad, load_model_config())
    good = persistence.save(tmp_path / "m.npz", trained)
    data = good.read_bytes()
    truncated = tmp_path / "cut.npz"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFileError, match="corrupt"):
        persistence.load(truncated, load_model_config())


def test_not_a_model(tmp_path):
    p = tmp_path / "other.npz"
    np.savez(p, x=np.zeros(3))
    with pytest.raises(ModelFileError, match="not a minibus model"):
        persistence.load(p, load_model_config())


def test_other_format_version(tmp_path, trained, monkeypatch):
    monkeypatch.setattr(persistence, "FORMAT_VERSION", 99)
    p = persistence.save(tmp_path / "future.npz", trained)
    monkeypatch.setattr(persistence, "FORMAT_VERSION", 1)
    with pytest.raises(ModelFileError, match="format version 99"):
        persistence.load(p, load_model_config())


def test_file_for_other_processes(tmp_path, trained):
    p = persistence.save(tmp_path / "m.npz", trained)
    data = load_yaml(DEFAULT_CONFIG_PATH)
    data["processes"].append(
        {
            "name": "social",
            "deficit": "loneliness",
            "ideal": 100,
            "rate": -0.4,
            "stimulus": "caress",
            "action": "cuddle",
            "effect": 7,
        }
    )
    other = tmp_path / "robot5.yaml"
    other.write_text(yaml.safe_dump(data))
    with pytest.raises(ModelFileError, match=r"made for processes \[sleep, feeding"):
        persistence.load(p, load_model_config(other))
    renamed = load_model_config(overrides=["processes.feeding.stimulus=apple"])
    with pytest.raises(ModelFileError, match="stimuli"):
        persistence.load(p, renamed)


def test_file_with_other_microstates(tmp_path, trained):
    p = persistence.save(tmp_path / "m.npz", trained)
    cfg = load_model_config(overrides=["dopamine.micro_t=10"])
    with pytest.raises(ModelFileError, match="shape"):
        persistence.load(p, cfg)


def test_params_are_stored_as_json(tmp_path, trained):
    p = persistence.save(tmp_path / "m.npz", trained)
    with np.load(p, allow_pickle=False) as z:
        assert json.loads(str(z["params"]))["eta"] == 0.995
        assert int(z["format_version"]) == persistence.FORMAT_VERSION


def test_save_into_missing_directory_or_onto_a_directory(tmp_path, trained):
    with pytest.raises(ModelFileError, match="does not exist"):
        persistence.save(tmp_path / "no" / "m.npz", trained)
    (tmp_path / "dir.npz").mkdir()
    with pytest.raises(ModelFileError, match="cannot save model"):
        persistence.save(tmp_path / "dir.npz", trained)
    assert sorted(os.listdir(tmp_path)) == ["dir.npz"]
