"""``shelfscan layout import FILE``: a site's slots, items and tags from ``layout.json``."""

from __future__ import annotations

from pathlib import Path

import click

from shelfscan.cli.common import emit, engine_for


@click.group()
def layout() -> None:
    """Site master data (layout.json)."""


@layout.command("import")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@click.pass_context
def import_(ctx: click.Context, file: Path) -> None:
    """Import slots, items and tags from FILE; importing it again changes nothing."""
    from shelfscan.sites.service import import_layout

    counts = import_layout(engine_for(ctx), file, source_name=file.name)
    emit({"slots": counts["slots"], "items": counts["items"], "tags": counts["tags"]})
