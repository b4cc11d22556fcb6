"""docs/services.md shows tested code: each Python block is an excerpt, word for word, of
the file its first line names (an example under examples/ or its test, which the tests
of tests/examples/ run), its config entry is the example's, and every link resolves."""

from __future__ import annotations

import re

import pytest
import yaml

from minibus.config.paths import REPO_ROOT

DOC = (REPO_ROOT / "docs" / "services.md").read_text(encoding="utf-8")
BLOCKS = re.findall(r"```python\n(.*?)```", DOC, re.S)


def test_the_guide_shows_the_mood_example_and_the_adapter():
    named = [block.splitlines()[0] for block in BLOCKS]
    assert {
        "# examples/mood/messages.py",
        "# examples/mood/service.py",
        "# tests/examples/test_mood.py",
        "# examples/adapter/sound.py",
        "# tests/examples/test_adapter.py",
    } <= set(named)
    assert 'Pub(self.keys.key("mood"), Mood)' in DOC and "check_service" in DOC and "MemoryHub" in DOC


@pytest.mark.parametrize("block", BLOCKS, ids=[b.splitlines()[0] for b in BLOCKS])
def test_each_python_block_is_an_excerpt_of_a_tested_file(block):
    first, _, code = block.partition("\n")
    path = REPO_ROOT / first.removeprefix("# ").strip()
    assert first.startswith("# ") and path.is_file(), f"a block must name its file on its first line: {first!r}"
    assert code.strip() and code.rstrip("\n") in path.read_text(encoding="utf-8"), (
        f"docs/services.md's block differs from {path.relative_to(REPO_ROOT)}: keep them in step"
    )


def test_the_config_entry_is_the_examples():
    (entry,) = yaml.safe_load((REPO_ROOT / "examples" / "mood" / "entry.yaml").read_text())["services"]
    shown = re.search(r"```yaml\n\s*- (\{name: mood.*?\})\n```", DOC, re.S).group(1)
    assert yaml.safe_load(shown) == entry
    adapter = yaml.safe_load((REPO_ROOT / "examples" / "adapter" / "robot.yaml").read_text())
    shown = yaml.safe_load(re.search(r"```yaml\n(devices:.*?)```", DOC, re.S).group(1))
    assert shown["devices"] == adapter["devices"] and shown["services"] == adapter["services"]


def test_every_link_resolves():
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", DOC):
        if "://" not in target:
            assert (REPO_ROOT / "docs" / target).resolve().exists(), target
