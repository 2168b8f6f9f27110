"""``shelfscan export``: stored data in other tools' formats: a pass as a Foxglove scene
(``foxglove PASS_ID --out scene.mcap``), a night as an EPCIS 2.0 document (``epcis --night DATE``)."""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

import click

from shelfscan.cli.common import emit, engine_for


@click.group()
def export() -> None:
    """Write stored data in other tools' formats."""


@export.command("foxglove")
@click.argument("pass_id")
@click.option(
    "--out",
    "out_path",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="The MCAP file to write (replaced if it exists).",
)
@click.pass_context
def foxglove(ctx: click.Context, pass_id: str, out_path: Path) -> None:
    """The pass's antenna and robot poses, slots, reference tags, estimates with their uncertainty
    and every tag's RSSI and phase, as an MCAP that opens in Foxglove (docs/foxglove.md)."""
    from shelfscan.observability.progress import board
    from shelfscan.reports.foxglove_scene import write_scene

    engine = engine_for(ctx)
    folder = out_path.parent if str(out_path.parent) else Path(".")
    if not folder.is_dir():
        raise click.UsageError(f"--out {out_path}: folder {folder} does not exist")
    # written beside the target and renamed at the end, so a failure leaves no half file behind
    fd, tmp = tempfile.mkstemp(prefix=f".{out_path.name}.", suffix=".part", dir=folder)
    try:
        with os.fdopen(fd, "wb") as out:
            summary = write_scene(engine, pass_id, out, progress=board())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 is for the temporary file, not the result
        os.replace(tmp, out_path)
    finally:
        Path(tmp).unlink(missing_ok=True)
        engine.dispose()
    emit({"out": str(out_path), **summary.as_json()})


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
