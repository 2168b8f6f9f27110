"""``shelfscan ingest FILE``: store one robot pass from ``.mcap``, ``.csv`` or ``.csv.gz``."""

from __future__ import annotations

from pathlib import Path

import click

from shelfscan.cli.common import emit, engine_for, progress


@click.command()
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--pass-id",
    default=None,
    help="Pass id (default: the file's shelfscan.pass metadata, else its name and hash).",
)
@click.option("--robot-id", default=None, help="Robot id (default: the file's shelfscan.pass metadata).")
@click.option(
    "--poses",
    "poses",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="An MCAP with the robot's transforms, for a reads-only MCAP.",
)
@click.pass_context
def ingest(
    ctx: click.Context, file: Path, pass_id: str | None, robot_id: str | None, poses: Path | None
) -> None:
    """Store the pass in FILE; a file already ingested is recognised and not stored twice."""
    from shelfscan.ingest.pipeline import ingest_file
    from shelfscan.observability.progress import board

    result = ingest_file(
        engine_for(ctx),
        file,
        pass_id=pass_id,
        robot_id=robot_id,
        poses_path=poses,
        source_name=file.name,
        progress=board(),
    )
    if result.duplicate:
        progress(f"{file.name}: already ingested as pass {result.pass_id}; nothing stored")
    elif result.reads_rejected:
        summary = ", ".join(f"{reason}: {count:,}" for reason, count in result.rejected_reasons.items())
        progress(f"{file.name}: rejected {result.reads_rejected:,} reads that cannot be placed ({summary})")
    emit(result.as_output())
