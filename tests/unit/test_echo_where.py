"""``minibus echo --where``: how a typed field compares with the text of the command line."""

import pytest

from minibus.bus.schemas import Decision
from minibus.cli.echo import _filters, _matches
from minibus.errors import UserError


def matches(msg, *items: str) -> bool:
    return all(_matches(getattr(msg, f), v) for f, v in _filters(list(items), type(msg)))


def test_an_idle_decision_matches_null_as_the_json_spells_it_and_none():
    idle = Decision(step=3, t=3.0, action=None)
    for spelling in ("null", "NULL", "None", "none"):
        assert matches(idle, f"action={spelling}")
    assert not matches(idle, "action=eat")
    eat = Decision(step=3, t=3.0, action="eat")
    assert matches(eat, "action=eat") and not matches(eat, "action=null")


def test_numbers_compare_as_numbers():
    d = Decision(step=5, t=5.0, action="eat", intensity=0.25)
    assert matches(d, "t=5") and matches(d, "t=5.0") and matches(d, "step=5") and matches(d, "intensity=.25")
    assert not matches(d, "t=5.5") and not matches(d, "step=6")
    assert matches(Decision(step=1, t=1.0, action=None, explored=True), "explored=true")  # booleans stay words


def test_an_unknown_field_is_one_line_naming_the_fields():
    with pytest.raises(UserError, match="FIELD one of"):
        _filters(["colour=red"], Decision)


def test_a_number_field_wants_a_number():
    for bad in ("t=abc", "step=nan", "intensity=inf", "step=1_0"):
        with pytest.raises(UserError, match="is a number"):
            _filters([bad], Decision)
    assert _filters(["t=5", "step=3", "action=eat", "wants=null"], Decision)


def test_a_sensor_topic_resolves_on_the_built_in_kinds_without_a_config():
    from minibus.bus.keys import Keys
    from minibus.bus.schemas import RfidReading
    from minibus.observe.topics import resolve

    key, model = resolve("sensor/rfid", Keys("mini"))
    assert key == Keys("mini").sensor("rfid") and model is RfidReading
