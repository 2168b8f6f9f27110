"""``shelfscan localize PASS_ID [--plugin NAME] [--param KEY=VALUE ...]`` (cli.md), and
``shelfscan localize --since DATE [--until DATE]``: localize every stored pass of a time range again."""

from __future__ import annotations

import json

import click

from shelfscan.cli.common import emit, engine_for, progress
from shelfscan.errors import InputError
from shelfscan.localize.runner import AUTO


def parse_params(pairs: tuple[str, ...]) -> dict[str, object]:
    """``KEY=VALUE`` pairs; a value that parses as JSON (numbers, booleans, lists) is taken as such."""
    params: dict[str, object] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise InputError(f"--param {pair!r}: expected KEY=VALUE")
        try:
            params[key] = json.loads(value)
        except json.JSONDecodeError:
            params[key] = value
    return params


def _pass_known(engine, pass_id: str) -> bool:  # type: ignore[no-untyped-def]
    """Whether the pass is stored (an unknown one goes the unsharded way, which names it in its error)."""
    from sqlalchemy import select
    from sqlalchemy.orm import Session

    from shelfscan.passes.models import Pass

    with Session(engine) as session:
        return session.scalar(select(Pass.id).where(Pass.pass_id == pass_id)) is not None


@click.command()
@click.argument("pass_id", required=False)
@click.option(
    "--plugin", default=AUTO, show_default=True, help="Localization plugin, or auto to pick per item."
)
@click.option(
    "--param", "param_pairs", multiple=True, metavar="KEY=VALUE", help="Plugin parameter (repeatable)."
)
@click.option(
    "--since",
    metavar="DATE",
    help="Instead of PASS_ID: every stored pass started at or after DATE (YYYY-MM-DD or an ISO date-time, UTC).",
)
@click.option("--until", metavar="DATE", help="With --since: only passes started before DATE.")
@click.pass_context
def localize(
    ctx: click.Context,
    pass_id: str | None,
    plugin: str,
    param_pairs: tuple[str, ...],
    since: str | None,
    until: str | None,
) -> None:
    """Run localization for a pass to completion, replacing earlier results of the same plugin.

    With --since (and --until) instead of PASS_ID, localize again every stored pass started in that
    range, oldest first, each as its own job; passes whose raw reads were pruned are skipped.
    """
    from shelfscan.flows.relocalize import finish_job, parse_when, relocalize, start_job

    params = parse_params(param_pairs)
    if pass_id is not None and since is not None:
        raise InputError("give either PASS_ID or --since DATE, not both")
    if since is None:
        if until is not None:
            raise InputError("--until needs --since DATE")
        if pass_id is None:
            raise InputError("give a PASS_ID, or --since DATE to localize every pass started since then")
    if since is not None:
        start = parse_when(since, field="--since")
        end = parse_when(until, field="--until") if until is not None else None
        engine = engine_for(ctx)
        outcome = relocalize(engine, since=start, until=end, plugin=plugin, params=params, say=progress)
        engine.dispose()
        emit(outcome)
        if outcome["failed"]:
            raise click.ClickException(
                f"{len(outcome['failed'])} of {outcome['passes']} pass(es) failed: "
                + "; ".join(f"{f['pass_id']}: {f['error']}" for f in outcome["failed"])
            )
        return
    engine = engine_for(ctx)
    job_id = start_job(engine, pass_id, plugin, params, owner="cli")
    try:
        from shelfscan.config import get_settings

        settings = get_settings()
        from shelfscan.flows.localize_shards import run_inline, shardable

        if shardable(plugin, settings) and _pass_known(engine, pass_id):
            summary = run_inline(engine, job_id, settings)
        else:
            from shelfscan.flows.localize_pass import run_localization

            summary = run_localization(engine, pass_id, plugin, params, job_pk=job_id)
    except BaseException as exc:
        finish_job(engine, job_id, None, exc)
        raise
    finish_job(engine, job_id, summary, None)
    emit(
        {
            "job_id": job_id,
            "status": "succeeded",
            "tags_located": summary["tags_located"],
            "items_located": summary["items_located"],
            "pass_id": pass_id,
            "plugins": summary["plugins"],
            "not_located": summary["not_located"],
        }
    )
