"""``shelfscan report misplaced|uncertain [--format json|csv|html]``, ``shelfscan report missing``."""

from __future__ import annotations

import sys

import click

from shelfscan.cli.common import engine_for

FORMAT = click.option(
    "--format", "fmt", type=click.Choice(["json", "csv", "html"]), default="json", show_default=True
)


@click.group()
def report() -> None:
    """Reports from the current inventory."""


@report.command()
@FORMAT
@click.pass_context
def misplaced(ctx: click.Context, fmt: str) -> None:
    """Items that are not in their assigned slot: P(assigned slot) below the misplaced threshold."""
    from shelfscan.reports.service import render_report

    _write(ctx, render_report, fmt)


@report.command()
@FORMAT
@click.pass_context
def uncertain(ctx: click.Context, fmt: str) -> None:
    """Items that need a look: neither clearly in their assigned slot nor clearly elsewhere."""
    from shelfscan.reports.service import render_uncertain

    _write(ctx, render_uncertain, fmt)


@report.command()
@click.option("--pass-id", default=None, help="The pass (default: the newest).")
@click.pass_context
def missing(ctx: click.Context, pass_id: str | None) -> None:
    """Items the pass's coverage calls missing (covered, unread in N covered passes in a row),
    unread (fewer so far) and not covered, as GET /v1/inventory/missing answers."""
    from shelfscan.cli.common import emit
    from shelfscan.db.engine import session_scope
    from shelfscan.inventory.queries import missing_items

    engine = engine_for(ctx)
    with session_scope(engine) as session:
        value = missing_items(session, pass_id=pass_id)
    engine.dispose()
    emit(value)


def _write(ctx: click.Context, render, fmt: str) -> None:  # type: ignore[no-untyped-def]
    from shelfscan.db.engine import session_scope

    engine = engine_for(ctx)
    with session_scope(engine) as session:
        text, _ = render(session, fmt)
    engine.dispose()
    sys.stdout.write(text if text.endswith("\n") else text + "\n")
