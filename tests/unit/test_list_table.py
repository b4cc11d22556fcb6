"""The table of ``minibus list`` (rich): aligned columns, numbers to the right, nothing
folded or coloured in a pipe."""

from minibus.cli.list import COLUMNS, render

ROWS = [
    {
        "service": "clock",
        "state": "running",
        "pid": 123,
        "host": "robot-head-computer.local",
        "uptime": 12.345,
        "msgs_in": 10,
        "msgs_out": 3,
        "rejected": 0,
        "dropped": 0,
        "errors": 0,
        "restarts": 0,
    },
    {"service": "perception", "state": "restarting", "pid": None, "restarts": 2},
]


def test_list_table_has_a_header_a_rule_and_one_aligned_row_per_service():
    lines = render(ROWS).splitlines()
    assert lines[0].split() == list(COLUMNS)
    assert set(lines[1]) <= {"─", "-", " "} and len(lines) == 4
    clock, perception = lines[2], lines[3]
    assert clock.split() == [
        "clock",
        "running",
        "123",
        "robot-head-computer.local",
        "12.3",
        "10",
        "3",
        "0",
        "0",
        "0",
        "0",
    ]
    assert perception.split() == ["perception", "restarting", *["-"] * 8, "2"]  # unanswered: "-"
    # numbers are right-aligned under their header: each ends where its header ends
    for column, value in (("pid", "123"), ("uptime", "12.3"), ("restarts", "0")):
        end = lines[0].index(column) + len(column)
        assert clock[end - len(value) : end] == value, column
    assert perception.endswith("2") and len(perception) == len(lines[0])


def test_in_a_pipe_rows_are_not_folded_nor_coloured():
    wide = [{**ROWS[0], "host": "h" * 150}]
    text = render(wide)
    assert "\x1b[" not in text
    assert len(text.splitlines()) == 3 and "h" * 150 in text


def test_a_forged_name_can_neither_drive_the_terminal_nor_be_read_as_markup():
    forged = [{**ROWS[0], "host": "\x1b[2J\x1b]0;owned\x07h\nfake row", "service": "[bold red]x[/]"}]
    text = render(forged)
    assert "\x1b" not in text and "\x07" not in text and len(text.splitlines()) == 3
    assert "\\x1b[2J" in text and "[bold red]x[/]" in text


def test_echo_cells_show_control_characters_as_escapes():
    from minibus.cli.echo import _cell

    assert _cell("\x1b]0;owned\x07 forged\nfake row") == "\\x1b]0;owned\\x07 forged\\nfake row"
    assert _cell({"a\r": ["\u202e", "ok"]}) == "a\\r=\\u202e,ok"
    assert _cell("dopamine") == "dopamine" and _cell("café") == "café"
