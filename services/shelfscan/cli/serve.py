"""``shelfscan serve``, ``shelfscan worker`` and ``shelfscan nightly``."""

from __future__ import annotations

import signal

import click

from shelfscan.cli.common import database_url, emit, engine_for
from shelfscan.config import Settings, get_settings


def settings_for(ctx: click.Context, **overrides: object) -> Settings:
    """The settings, with the database of ``--db`` and any command-line overrides."""
    values = {"database_url": database_url(ctx), **{k: v for k, v in overrides.items() if v is not None}}
    return get_settings().model_copy(update=values)


@click.command()
@click.option("--host", default="127.0.0.1", show_default=True)
@click.option("--port", default=8000, show_default=True, type=int)
@click.option(
    "--worker/--no-worker",
    "serve_worker",
    default=None,
    help="Run a job worker in this process (default: only on SQLite).",
)
@click.option(
    "--processes",
    default=1,
    show_default=True,
    type=click.IntRange(min=1),
    help="HTTP server processes (PostgreSQL; each serves its own /metrics).",
)
@click.pass_context
def serve(ctx: click.Context, host: str, port: int, serve_worker: bool | None, processes: int) -> None:
    """Serve the HTTP API (and, on the embedded SQLite default, an in-process worker)."""
    settings = settings_for(ctx, serve_worker=serve_worker)
    run_server(settings, host, port, processes=processes)


def run_server(settings: Settings, host: str, port: int, *, processes: int = 1) -> None:
    import os

    import uvicorn

    from shelfscan.api.app import create_app
    from shelfscan.db.engine import create, is_sqlite
    from shelfscan.observability.logging import configure

    configure(settings.log_level)
    if processes == 1:
        uvicorn.run(create_app(settings), host=host, port=port, log_config=None, access_log=False)
        return
    probe = create(settings.database_url)
    sqlite = is_sqlite(probe)
    probe.dispose()
    if sqlite:
        raise click.UsageError("--processes above 1 needs PostgreSQL (SQLite has one writer)")
    # Child processes build the app from the environment, so hand them these settings through it.
    os.environ["SHELFSCAN_DATABASE_URL"] = settings.database_url
    if settings.serve_worker is not None:
        os.environ["SHELFSCAN_SERVE_WORKER"] = str(settings.serve_worker).lower()
    uvicorn.run(
        "shelfscan.api.app:app_from_environment",
        factory=True,
        host=host,
        port=port,
        workers=processes,
        log_config=None,
        access_log=False,
    )


@click.command()
@click.option("--burst", is_flag=True, help="Exit once no job is runnable instead of waiting for more.")
@click.option("--lease-s", type=float, default=None, help="Lease length (default: the job_lease_s setting).")
@click.option(
    "--poll-s", type=float, default=None, help="Idle poll interval (default: the job_poll_s setting)."
)
@click.option(
    "--kind",
    "kinds",
    multiple=True,
    metavar="KIND",
    help="Run only jobs of this kind (repeatable; e.g. localize_shard for a worker that holds one "
    "shard's reads at a time, never a whole pass). Default: every kind.",
)
@click.pass_context
def worker(
    ctx: click.Context, burst: bool, lease_s: float | None, poll_s: float | None, kinds: tuple[str, ...]
) -> None:
    """Run jobs from the queue; any number may run against one PostgreSQL database."""
    from shelfscan.errors import InputError
    from shelfscan.flows.job_kinds import job_kinds
    from shelfscan.flows.workers import make_worker
    from shelfscan.observability.logging import configure

    settings = settings_for(ctx, job_lease_s=lease_s, job_poll_s=poll_s)
    configure(settings.log_level)
    known = job_kinds(settings)
    unknown = sorted(set(kinds) - set(known))
    if unknown:  # before the database is opened: a typo changes nothing
        raise InputError(f"--kind {unknown[0]!r}: no such job kind ({', '.join(sorted(known))})")
    engine = engine_for(ctx)
    runner = make_worker(engine, settings)
    if kinds:
        runner.kinds = {k: v for k, v in known.items() if k in kinds}
    # SIGTERM (systemd, docker stop) finishes the job in hand, then exits.
    signal.signal(signal.SIGTERM, lambda *_: runner.stop.set())
    try:
        runner.run(burst=burst)
    except KeyboardInterrupt:
        runner.stop.set()
    finally:
        engine.dispose()


@click.command()
@click.option("--date", "day", default=None, help="The night, as YYYY-MM-DD (default: today, UTC).")
@click.pass_context
def nightly(ctx: click.Context, day: str | None) -> None:
    """Localize what the night's passes lack, then compute, store, write and post the misplacement report."""
    from shelfscan.flows.nightly import run_nightly

    settings = settings_for(ctx)
    engine = engine_for(ctx)
    try:
        emit(run_nightly(engine, settings, date=day, schedule="manual"))
    finally:
        engine.dispose()
