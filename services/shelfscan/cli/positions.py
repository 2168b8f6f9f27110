"""``shelfscan positions`` and ``shelfscan tags`` (cli.md; output as formats.md section 4)."""

from __future__ import annotations

import click

from shelfscan.cli.common import emit, engine_for


@click.command()
@click.option("--pass-id", default=None, help="Only estimates from this pass.")
@click.option("--plugin", default=None, help="Only estimates from this plugin.")
@click.option(
    "--gtin", default=None, help="Only the units of this product (GTIN-8/12/13/14), by their tags' EPCs."
)
@click.option("--format", "fmt", type=click.Choice(["json"]), default="json", show_default=True)
@click.pass_context
def positions(
    ctx: click.Context, pass_id: str | None, plugin: str | None, gtin: str | None, fmt: str
) -> None:
    """The latest position of every located item."""
    from shelfscan.db.engine import session_scope
    from shelfscan.inventory.queries import item_positions

    engine = engine_for(ctx)
    with session_scope(engine) as session:
        rows = item_positions(session, pass_id=pass_id, plugin=plugin, gtin=gtin)
    engine.dispose()
    # formats.md section 4 fields only: outside tools parse exactly these.
    keep = (
        "item_id",
        "position_m",
        "sigma_m",
        "orientation",
        "slot_id",
        "plugin",
        "pass_id",
        "observed_at",
        "status",
        "most_probable_slot_id",
        "slot_probabilities",
    )
    emit([{k: r[k] for k in keep if k in r} for r in rows])


@click.command()
@click.option("--pass-id", default=None, help="Only estimates from this pass.")
@click.option("--plugin", default=None, help="Only estimates from this plugin.")
@click.option("--format", "fmt", type=click.Choice(["json"]), default="json", show_default=True)
@click.pass_context
def tags(ctx: click.Context, pass_id: str | None, plugin: str | None, fmt: str) -> None:
    """Per-tag positions, newest per EPC."""
    from shelfscan.db.engine import session_scope
    from shelfscan.inventory.queries import tag_positions

    engine = engine_for(ctx)
    with session_scope(engine) as session:
        rows = tag_positions(session, pass_id=pass_id, plugin=plugin)
    engine.dispose()
    emit(rows)
