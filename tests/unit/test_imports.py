"""Loading a class a config names: every problem is one ConfigError line."""

import sys

import pytest

from minibus.config.imports import load_class
from minibus.errors import ConfigError
from minibus.service import Service


def test_a_module_that_does_not_parse_is_one_line_naming_the_file_and_line(tmp_path, monkeypatch):
    (tmp_path / "brokenpkg_syntax.py").write_text("def f(:\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ConfigError) as err:
        load_class("brokenpkg_syntax:X", Service, "service class")
    message = str(err.value)
    assert "\n" not in message and "brokenpkg_syntax.py, line 1" in message
    sys.modules.pop("brokenpkg_syntax", None)


def test_a_missing_module_and_a_missing_class_are_one_line_each():
    with pytest.raises(ConfigError, match="cannot load service class 'no_such_module_xyz:X'"):
        load_class("no_such_module_xyz:X", Service, "service class")
    with pytest.raises(ConfigError, match="cannot load service class 'minibus.service:Nope'"):
        load_class("minibus.service:Nope", Service, "service class")
