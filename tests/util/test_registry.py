"""assistron.util.registry: one name, one entry; built-ins imported on first use; errors list
names."""

import sys

import pytest

from assistron.errors import ConfigError
from assistron.util.registry import Registry


def test_an_entry_is_registered_once_and_found_by_name():
    reg: Registry[int] = Registry("widget")
    reg.register("a")(1)
    reg.add("a", 1)  # the same entry again is fine (a module imported twice)
    assert reg.get("a") == 1 and "a" in reg and reg.names() == ("a",)
    with pytest.raises(ValueError, match="widget named 'a' is already registered"):
        reg.add("a", 2)
    reg.remove("a")
    reg.add("a", 2)  # gone, so free again
    assert reg.get("a") == 2


def test_a_built_in_module_is_imported_only_when_its_name_is_asked_for(tmp_path, monkeypatch):
    (tmp_path / "widget_plugin.py").write_text(
        "from tests_registry_target import REG\nREG.add('late', 42)\n"
    )
    reg: Registry[int] = Registry("widget", {"late": "widget_plugin"})
    target = type(sys)("tests_registry_target")
    target.REG = reg
    monkeypatch.setitem(sys.modules, "tests_registry_target", target)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "widget_plugin", raising=False)
    assert "late" in reg and reg.names() == ("late",)
    assert "widget_plugin" not in sys.modules  # listed, not imported
    assert reg.get("late") == 42 and "widget_plugin" in sys.modules


def test_an_unknown_name_is_a_config_error_listing_the_known_ones():
    reg: Registry[int] = Registry("widget", {"b": "nowhere"})
    reg.add("a", 1)
    with pytest.raises(ConfigError, match="unknown widget 'c'; use one of b, a"):
        reg.get("c")
