"""The real ``shelfscan`` command run in-process (click's runner): no interpreter start per call."""

from __future__ import annotations

import json

from click.testing import CliRunner
from shelfscan.cli.main import cli


def run_cli(db_url: str, *args: str) -> dict:
    """Run ``shelfscan --db URL ARGS`` and return its JSON stdout; fail on a non-zero exit."""
    result = CliRunner().invoke(cli, ["--db", db_url, *args], catch_exceptions=False)
    assert result.exit_code == 0, f"shelfscan {' '.join(args)} exited {result.exit_code}: {result.output}"
    return json.loads(result.stdout)
