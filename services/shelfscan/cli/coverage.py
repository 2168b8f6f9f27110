"""``shelfscan coverage``: which slots the passes covered, per pass, slot and night; and deciding it
for passes stored before coverage existed."""

from __future__ import annotations

import click

from shelfscan.cli.common import emit, engine_for, progress


@click.group()
def coverage() -> None:
    """Which slots the robot's antennas covered (docs/service.md, "Coverage")."""


@coverage.command("compute")
@click.argument("pass_ids", nargs=-1)
@click.option("--all-missing", is_flag=True, help="Every pass with raw reads and no coverage yet.")
@click.pass_context
def compute(ctx: click.Context, pass_ids: tuple[str, ...], all_missing: bool) -> None:
    """Decide (again) which slots each pass covered, from its stored reads, with the current
    settings; prints one summary per pass as a JSON list."""
    from sqlalchemy import select

    from shelfscan.config import get_settings
    from shelfscan.coverage.models import SlotCoverage
    from shelfscan.coverage.service import store_pass_coverage
    from shelfscan.db.engine import session_scope
    from shelfscan.passes.models import Pass
    from shelfscan.passes.service import get_pass

    if not pass_ids and not all_missing:
        raise click.UsageError("name at least one PASS_ID, or --all-missing")
    engine = engine_for(ctx)
    settings = get_settings()
    with session_scope(engine) as session:
        keys = [get_pass(session, p).id for p in pass_ids]
        if all_missing:
            keys += [
                pk
                for pk in session.scalars(
                    select(Pass.id)
                    .where(Pass.reads_pruned_at.is_(None), ~Pass.id.in_(select(SlotCoverage.pass_pk)))
                    .order_by(Pass.id)
                )
                if pk not in keys
            ]
    out = []
    # one transaction per pass: a pass that cannot be decided leaves the ones before it stored
    for pk in keys:
        with session_scope(engine) as session:
            summary = store_pass_coverage(session, pk, settings)
        progress(
            f"coverage {summary['pass_id']}: {summary['slots_covered']}/{summary['slots']} slots covered"
        )
        out.append(summary)
    engine.dispose()
    emit(out)


@coverage.command("pass")
@click.argument("pass_id")
@click.pass_context
def of_pass(ctx: click.Context, pass_id: str) -> None:
    """One pass's coverage: share covered, the uncovered slots, one record per slot."""
    from shelfscan.coverage.service import pass_coverage

    _show(ctx, lambda session, settings: pass_coverage(session, pass_id))


@coverage.command("slot")
@click.argument("slot_id")
@click.pass_context
def of_slot(ctx: click.Context, slot_id: str) -> None:
    """One slot's coverage in every pass, the passes that covered it, its items' states now."""
    from shelfscan.coverage.service import slot_coverage

    _show(ctx, lambda session, settings: slot_coverage(session, slot_id, settings))


@coverage.command("night")
@click.option("--date", "day", default=None, help="The night's date, YYYY-MM-DD (default: today).")
@click.option("--records/--no-records", default=True, help="Include one record per slot.")
@click.pass_context
def of_night(ctx: click.Context, day: str | None, records: bool) -> None:
    """A night's coverage: share of the site covered, uncovered slots, and the items missing,
    unread and not covered."""
    from shelfscan.reports.coverage import night_coverage_report

    _show(ctx, lambda session, settings: night_coverage_report(session, settings, day, records=records))


def _show(ctx: click.Context, answer) -> None:  # type: ignore[no-untyped-def]
    from shelfscan.config import get_settings
    from shelfscan.db.engine import session_scope

    engine = engine_for(ctx)
    with session_scope(engine) as session:
        value = answer(session, get_settings())
    engine.dispose()
    emit(value)
