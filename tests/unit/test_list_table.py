"""The table of ``minibus list`` (rich): aligned columns, numbers to the right, nothing
folded or coloured in a pipe."""

from minibus.cli.list import COLUMNS, render

ROWS = [
    {"service": "clock", "state": "running", "pid": 123, "host": "robot-head-computer.local", "uptime": 12.345,
     "msgs_in": 10, "msgs_out": 3, "rejected": 0, "dropped": 0, "errors": 0, "restarts": 0},
    {"service": "perception", "state": "restarting", "pid": None, "restarts": 2},
]


def test_list_table_has_a_header_a_rule_and_one_aligned_row_per_service():
    lines = render(ROWS).splitlines()
    assert lines[0].split() == list(COLUMNS)
    assert set(lines[1]) <= {"─", "-", " "} and len(lines) == 4
    clock, perception = lines[2], lines[3]
    assert clock.split() == ["clock", "running", "123", "robot-head-computer.local", "12.3", "10", "3", "0", "0",
                             "0", "0"]
    assert perception.split() == ["perception", "restarting", *["-"] * 8, "2"]  # unanswered: "-"
    # numbers are right-aligned under their header: each ends where its header ends
    for column, value in (("pid", "123"), ("uptime", "12.3"), ("restarts", "0")):
        end = lines[0].index(column) + len(column)
        assert clock[end - len(value):end] == value, column
    assert perception.endswith("2") and len(perception) == len(lines[0])


def test_in_a_pipe_rows_are_not_folded_nor_coloured():
    wide = [{**ROWS[0], "host": "h" * 150}]
    text = render(wide)
    assert "\x1b[" not in text
    assert len(text.splitlines()) == 3 and "h" * 150 in text
