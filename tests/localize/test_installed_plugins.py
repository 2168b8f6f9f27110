"""The shipped localization plugins are installed, load, join ``auto`` by declaration and are the
classes their own suites hold to the conformance suite."""

import importlib

import pytest
from shelfscan.localize.registry import installed

SHIPPED = ("mrl", "hologram", "3dloc")
#: the class each plugin's own tests run ``check_localizer`` on, on its default conformance scene
#: (plugins/mrl/tests/test_mrl_plugin.py, plugins/hologram/tests/test_hologram_conformance.py,
#: plugins/threedloc/tests/test_threedloc_plugin.py)
CHECKED = {
    "mrl": ("shelfscan_mrl.plugin", "MrlLocalizer"),
    "hologram": ("shelfscan_hologram.plugin", "HologramLocalizer"),
    "3dloc": ("shelfscan_threedloc.plugin", "ThreeDLocLocalizer"),
}


def test_the_shipped_plugins_are_installed_and_load():
    registry = installed()
    assert not registry.errors, f"plugins failed to load: {registry.errors}"
    missing = [name for name in SHIPPED if name not in registry.plugins]
    assert not missing, f"shipped plugins not installed: {missing} (run `make setup`)"


def test_the_shipped_plugins_declare_the_auto_chain():
    # 3dloc first (only it gives tag-array boxes an orientation), then mrl, the hologram last;
    # the gaps leave room for third-party plugins between them
    orders = {name: installed().get(name).auto_order for name in SHIPPED}
    assert orders == {"3dloc": 10, "mrl": 50, "hologram": 90}


@pytest.mark.parametrize("name", SHIPPED)
def test_the_installed_plugin_is_the_class_its_suite_checks(name):
    # Running the conformance suite here too ran it twice on each plugin; what this file adds is
    # that the class the entry point loads is the one that passed it there.
    module, attr = CHECKED[name]
    assert installed().get(name).cls is getattr(importlib.import_module(module), attr)
