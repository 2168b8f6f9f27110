"""The examples in docs/formats.md do what the page says they do."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from _deploy_cli import run_cli

DOC = (Path(__file__).resolve().parents[2] / "docs" / "formats.md").read_text()


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", DOC, flags=re.DOTALL)


def _shown_output(after: str) -> dict:
    """The ``# {...}`` line of the sh block that runs ``after``."""
    block = next(b for b in _blocks("sh") if after in b)
    return json.loads(next(line[2:] for line in block.splitlines() if line.startswith("# {")))


def test_mcap_writer_example_ingests_without_rejects(db_url, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(next(b for b in _blocks("python") if "Writer(f)" in b), "formats.md", "exec"), {})  # noqa: S102 - the doc's own example
    out = run_cli(db_url, "ingest", str(tmp_path / "pass.mcap"))
    assert out == _shown_output("shelfscan ingest pass.mcap")


def test_csv_example_ingests(db_url, tmp_path):
    path = tmp_path / "pass.csv"
    path.write_text(_blocks("csv")[0])
    out = run_cli(db_url, "ingest", str(path), "--pass-id", "P-20261213-A01")
    assert out["reads_stored"] == 3 and out["reads_rejected"] == 0


def test_layout_example_imports_as_shown(db_url, tmp_path):
    path = tmp_path / "layout.json"
    path.write_text(next(b for b in _blocks("json") if '"slots"' in b))
    shown = _shown_output("shelfscan layout import layout.json")
    assert run_cli(db_url, "layout", "import", str(path)) == shown
    assert run_cli(db_url, "layout", "import", str(path)) == shown  # twice changes nothing


@pytest.mark.parametrize(
    "needle",
    [
        '"item_id": "BOX-000007", "position_m"',
        '"epc": "E28011606000020912345678", "position_m"',
        '"assigned_slot_id"',
        '"preset": "aisle"',
    ],
)
def test_output_examples_are_valid_json(needle):
    block = next(b for b in _blocks("json") if needle in b)
    json.loads(block)


def test_layout_gln_example_imports(db_url, tmp_path):
    path = tmp_path / "layout.json"
    path.write_text(next(b for b in _blocks("json") if '"gln"' in b))
    assert run_cli(db_url, "layout", "import", str(path))["slots"] == 1
