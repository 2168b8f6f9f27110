"""``shelfscan export epcis --night DATE``: a night's inventory as an EPCIS 2.0 document."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from shelfscan.cli.common import engine_for


@click.group()
def export() -> None:
    """Export the inventory in a standard's form."""


@export.command()
@click.option(
    "--night",
    default=None,
    help="The night's date, YYYY-MM-DD (the night ending that morning); default today.",
)
@click.option(
    "--out",
    "out",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write here, not to stdout.",
)
@click.pass_context
def epcis(ctx: click.Context, night: str | None, out: Path | None) -> None:
    """The night's ObjectEvents (one per item located, one more per misplacement) as EPCIS 2.0
    JSON-LD (docs/epcis.md)."""
    from shelfscan.config import get_settings
    from shelfscan.db.engine import session_scope
    from shelfscan.reports.epcis import night_document

    engine = engine_for(ctx)
    with session_scope(engine) as session:
        document = night_document(session, get_settings(), night)
    engine.dispose()
    text = json.dumps(document, indent=1) + "\n"
    if out is None:
        sys.stdout.write(text)
    else:
        out.write_text(text)
