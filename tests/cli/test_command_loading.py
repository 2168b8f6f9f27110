"""The command line imports only the command that runs; add-on commands load the same way."""

from __future__ import annotations

import subprocess
import sys
from importlib.metadata import EntryPoint

import pytest
from click.testing import CliRunner
from shelfscan.cli import main as cli_main

PROBE = """
import sys
from shelfscan.cli.main import cli
try:
    cli.main(["report", "--help"], standalone_mode=False)
finally:
    print(sorted(m for m in ("shelfscan_llrp", "shelfscan.api.app", "shelfscan.localize.runner") if m in sys.modules))
"""


def test_one_command_does_not_import_the_others():
    done = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True)
    assert "misplaced" in done.stdout  # report's help ran
    assert done.stdout.strip().splitlines()[-1] == "[]"


def _with_add_ons(monkeypatch: pytest.MonkeyPatch, *add_ons: EntryPoint) -> None:
    monkeypatch.setattr(cli_main, "entry_points", lambda group: list(add_ons))
    monkeypatch.setattr(cli_main.cli, "_add_ons", None)
    monkeypatch.setattr(cli_main.cli, "commands", dict(cli_main.cli.commands))


def test_a_broken_add_on_is_named_and_the_rest_still_works(monkeypatch):
    broken = EntryPoint(name="broken", value="no_such_module_here:cmd", group=cli_main.COMMANDS_GROUP)
    _with_add_ons(monkeypatch, broken)
    result = CliRunner().invoke(cli_main.cli, ["--help"])
    assert result.exit_code == 0
    assert "failed to load" in result.stderr and "'broken'" in result.stderr
    assert "positions" in result.stdout and "broken" not in result.stdout
    assert CliRunner().invoke(cli_main.cli, ["tags", "--help"]).exit_code == 0
    assert CliRunner().invoke(cli_main.cli, ["broken"]).exit_code == 2  # no such command


def test_an_add_on_taking_a_built_in_name_is_refused(monkeypatch):
    clash = EntryPoint(name="report", value="somewhere:report", group=cli_main.COMMANDS_GROUP)
    _with_add_ons(monkeypatch, clash)
    with pytest.raises(SystemExit, match="clashes with a built-in command"):
        cli_main.cli.list_commands(None)  # type: ignore[arg-type]
