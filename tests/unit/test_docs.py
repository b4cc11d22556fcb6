"""Minibus stands alone: what the repository ships is complete without anything beside it,
and docs/model.md states the model the code implements (every equation, every departure)."""

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: what a shipped file must not name (spelt in pieces, so that this file does not): a sibling
#: checkout, the path of the machine the code was written on, a model document other than
#: docs/model.md
OUTSIDE = ["../" + "shared", "/wo" + "rk/", "/ho" + "me/", "/Us" + "ers/", "MODEL" + ".md"]
SUFFIXES = {".py", ".md", ".yaml", ".yml", ".json5", ".json", ".toml", ".txt", ".cfg", ""}


def shipped_text_files():
    """Every file the repository ships (tracked by git: not a venv, results or state that
    happen to lie in the work tree, such as CI's .ci-venv)."""
    names = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for name in filter(None, names.decode().split("\0")):
        path = ROOT / name
        if path.suffix in SUFFIXES and path.is_file():
            try:
                yield path, path.read_text(encoding="utf-8")
            except (UnicodeDecodeError, OSError):
                continue


def test_no_shipped_file_names_a_path_outside_the_repository():
    found = [
        f"{p.relative_to(ROOT)}: {needle}" for p, text in shipped_text_files() for needle in OUTSIDE if needle in text
    ]
    assert found == []


def test_docs_model_states_every_equation_and_departure():
    text = (ROOT / "docs" / "model.md").read_text(encoding="utf-8")
    for n in range(1, 12):
        assert re.search(rf"Eq\. {n}\b", text), f"Eq. {n} missing"
    for departure in (
        "Departure (Eq. 5",
        "Departure (Eq. 7",
        "Departure (Eq. 11",
        "Departure (the motivation formula)",
        "Candidate rule",
    ):
        assert departure in text
    for experiment in ("anticipation", "timing", "users", "selection", "wellbeing"):
        assert f"### {experiment}" in text
