"""User profiles: loading and validating the YAML files, and picking the current profile."""

from pathlib import Path

import pytest

from minibus.config.runtime import REPO_ROOT
from minibus.errors import ConfigError
from services.users import ProfileBook, load_profiles

STIMULI = ("broccoli", "lights_off", "user", "water")


def write(tmp_path: Path, name: str, text: str) -> Path:
    (tmp_path / name).write_text(text)
    return tmp_path


def test_the_shipped_profiles_load_and_missing_stimuli_get_the_default():
    profiles = load_profiles(REPO_ROOT / "config" / "users", STIMULI, default_beta=0.7)
    assert sorted(profiles) == ["ana", "ben"]
    assert profiles["ana"].beta == {"broccoli": 1.5, "lights_off": 1.0, "user": 1.2, "water": 1.0}
    assert profiles["ana"].name == "Ana"
    assert profiles["ben"].beta["lights_off"] == 0.7  # ben's file leaves it out


def test_an_unknown_stimulus_is_an_error_naming_the_file(tmp_path):
    write(tmp_path, "cleo.yaml", "{user_id: cleo, beta: {cake: 2.0}}")
    with pytest.raises(ConfigError, match=r"cleo\.yaml: unknown stimulus 'cake'"):
        load_profiles(tmp_path, STIMULI)


@pytest.mark.parametrize(
    "text, message",
    [
        ("{user_id: Cleo}", "user_id"),
        ("{user_id: cleo, beta: {water: 11}}", "beta of 'water' must be in"),
        ("{user_id: cleo, colour: red}", "colour"),
        ("user_id: [unclosed", "cannot read"),
    ],
)
def test_invalid_profiles_are_config_errors(tmp_path, text, message):
    write(tmp_path, "cleo.yaml", text)
    with pytest.raises(ConfigError, match=message) as err:
        load_profiles(tmp_path, STIMULI)
    assert "cleo.yaml" in str(err.value)


def test_duplicate_ids_and_a_missing_directory_are_errors(tmp_path):
    write(tmp_path, "a.yaml", "{user_id: ana}")
    write(tmp_path, "b.yml", "{user_id: ana}")
    with pytest.raises(ConfigError, match="already defined"):
        load_profiles(tmp_path, STIMULI)
    with pytest.raises(ConfigError, match="does not exist"):
        load_profiles(tmp_path / "nope", STIMULI)


def test_current_profile_nobody_known_unknown_and_unrecognised():
    profiles = load_profiles(REPO_ROOT / "config" / "users", STIMULI)
    book = ProfileBook(profiles, STIMULI, default_beta=1.0, anonymous_id="guest")
    assert book.current(False, "ana") == (None, {})
    assert book.current(True, "ana") == ("ana", profiles["ana"].beta)
    default = {s: 1.0 for s in STIMULI}
    assert book.current(True, "zoe") == ("zoe", default)
    assert book.current(True, None) == ("guest", default)
    assert book.unknown == {"zoe", "guest"}
