"""A service outside minibus/ with a key and a message of its own (tests/fixtures/mood),
added to a config and nothing else: the ACL allows its key, a recording of a sim run has
its channel with its JSON schema, and `minibus echo mood` decodes it. The CLI runs in the
test's tmp_path, where the package lies beside the config, as a user's would."""

from __future__ import annotations

import json
import shutil

from mcap.reader import make_reader

from minibus.bus.secdir import read_acl
from minibus.config.runtime import REPO_ROOT, read_yaml
from tests.fixtures.mood import Mood

ROBOT = read_yaml(REPO_ROOT / "config" / "robot.yaml")
MOOD = {"name": "mood", "class": "tests.fixtures.mood:MoodService", "group": "perception"}
CONFIG = {**ROBOT, "services": [*ROBOT["services"], MOOD]}


def beside_the_config(tmp_path) -> None:
    """``tests.fixtures.mood`` in the CLI's working directory (found there: minibus.cli.main)."""
    for package in ("tests", "tests/fixtures"):
        (tmp_path / package).mkdir(exist_ok=True)
        shutil.copy(REPO_ROOT / package / "__init__.py", tmp_path / package / "__init__.py")
    shutil.copytree(
        REPO_ROOT / "tests" / "fixtures" / "mood",
        tmp_path / "tests" / "fixtures" / "mood",
        ignore=shutil.ignore_patterns("__pycache__"),
    )


def test_a_services_own_message_is_allowed_recorded_and_echoed(cli_factory, tmp_path):
    cli = cli_factory(CONFIG)
    beside_the_config(tmp_path)
    res = cli.run("security", "init", str(tmp_path / "sec"), "--auth", "usrpwd", timeout=120)
    assert res.returncode == 0, res.stderr
    acl = read_acl(tmp_path / "sec" / "acl.json5")
    puts = {r["id"].removesuffix("-put"): r["key_exprs"] for r in acl["rules"] if r["id"].endswith("-put")}
    assert "mini/mini/mood" in puts["mood"] and not any("mini/mini/mood" in v for k, v in puts.items() if k != "mood")

    out = tmp_path / "run.mcap"
    res = cli.run("up", "--sim", "--steps", "8", "--seed", "3", "--record", str(out), timeout=180)
    assert res.returncode == 0, res.stderr[-3000:]
    info = json.loads(cli.run("info", str(out), "--json", config=False).stdout)
    topics = {t["key"]: (t["count"], t["schema"]) for t in info["topics"]}
    assert topics["mini/mini/mood"][1] == "Mood" and topics["mini/mini/mood"][0] >= 1, topics
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    (chan,) = [c for c in summary.channels.values() if c.topic == "mini/mini/mood"]
    schema = summary.schemas[chan.schema_id]
    assert schema.encoding == "jsonschema" and json.loads(schema.data) == Mood.model_json_schema()

    cli.up("--tick", "0.2", "--state", str(tmp_path / "state"))
    res = cli.run("echo", "mood", "--json", "--count", "2", "--timeout", "60", timeout=90)
    assert res.returncode == 0, res.stderr
    lines = [json.loads(line) for line in res.stdout.splitlines() if line.startswith("{")]
    assert len(lines) == 2 and all(line["key"] == "mini/mini/mood" for line in lines)
    moods = [Mood.model_validate({k: v for k, v in line.items() if k != "key"}) for line in lines]
    assert all(-1.0 <= m.valence <= 1.0 for m in moods) and moods[1].step > moods[0].step
