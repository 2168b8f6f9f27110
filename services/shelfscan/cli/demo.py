"""``shelfscan demo``: the whole service on the embedded SQLite default, in one command.

Simulates the ``aisle`` preset, imports its layout, ingests the pass, localizes it through the job
queue, prints the misplaced items and, apart, those that need a look, and a demo token, then
serves the API.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from shelfscan.cli.common import emit, engine_for, progress


@click.command()
@click.option("--host", default="127.0.0.1", show_default=True)
@click.option("--port", default=8000, show_default=True, type=int)
@click.option("--seed", default=1, show_default=True, type=int, help="Simulator seed.")
@click.option(
    "--workdir",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("shelfscan-demo"),
    show_default=True,
    help="Where the simulated pass files are written.",
)
@click.option(
    "--serve/--no-serve", "do_serve", default=True, help="Serve the API afterwards (default) or stop."
)
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override a setting of the aisle simulation (docs/simulator.md), e.g. --set n_bays=4 for a shorter aisle.",
)
@click.pass_context
def demo(
    ctx: click.Context,
    host: str,
    port: int,
    seed: int,
    workdir: Path,
    do_serve: bool,
    overrides: tuple[str, ...],
) -> None:
    """Simulate an aisle, load, ingest and localize it, report misplaced items, and serve the API."""
    from shelfscan.auth.service import create_token
    from shelfscan.cli.serve import run_server, settings_for
    from shelfscan.db.engine import session_scope
    from shelfscan.flows.workers import make_worker
    from shelfscan.ingest.pipeline import ingest_file
    from shelfscan.jobs.queue import enqueue
    from shelfscan.jobs.runs import get_job_json
    from shelfscan.reports.service import misplacement_report
    from shelfscan.sim import simulate, write_pass
    from shelfscan.sim.config import parse_override
    from shelfscan.sites.service import import_layout

    settings = settings_for(ctx)
    engine = engine_for(ctx)
    progress(f"demo: simulating the aisle preset (seed {seed}) into {workdir}/")
    write_pass(simulate("aisle", seed, **dict(parse_override(text) for text in overrides)), workdir)
    counts = import_layout(engine, workdir / "layout.json", source_name=str(workdir / "layout.json"))
    progress(f"demo: layout: {counts}")
    ingested = ingest_file(engine, workdir / "pass.mcap", source_name="pass.mcap")
    progress(
        f"demo: pass {ingested.pass_id}: {ingested.reads_stored} reads stored"
        + (" (already ingested)" if ingested.duplicate else "")
    )
    with session_scope(engine) as session:
        job_id = enqueue(session, "localize", pass_pk=ingested.pass_pk, plugin="auto", params={}).id
    # The same worker code the service runs, here in the foreground until the queue is drained.
    make_worker(engine, settings).run(burst=True)
    with session_scope(engine) as session:
        job = get_job_json(session, job_id)
        report = misplacement_report(session)
        token, _ = create_token(session, ["admin"], name="demo")
    if job["state"] != "succeeded":
        raise click.ClickException(f"localization job {job_id} {job['state']}: {job['error']}")
    result = job["result"] or {}
    progress(f"demo: localized {result.get('items_located')} items, {result.get('tags_located')} tags")
    progress(f"demo: {report['summary']['misplaced']} misplaced item(s):")
    for row in report["rows"]:
        progress(
            f"  {row['item_id']}: assigned {row['assigned_slot_id']}, most probably in "
            f"{row['most_probable_slot_id'] or 'no slot'}, {row['distance_m']:.2f} m away "
            f"(confidence {row['confidence']:.2f})"
        )
    progress(f"demo: {report['summary']['uncertain']} item(s) need a look:")
    for row in report["uncertain"]:
        progress(f"  {row['item_id']}: {row['reason']}")
    url = f"http://{host}:{port}"
    emit(
        {
            "pass_id": ingested.pass_id,
            "job_id": job_id,
            "items_located": result.get("items_located"),
            "misplaced": report["summary"]["misplaced"],
            "misplaced_item_ids": [r["item_id"] for r in report["rows"]],
            "uncertain": report["summary"]["uncertain"],
            "uncertain_item_ids": [r["item_id"] for r in report["uncertain"]],
            "token": token,
            "url": url,
        }
    )
    engine.dispose()
    if do_serve:
        progress(
            f"demo: serving {url}  (try: curl -H 'Authorization: Bearer {token}' {url}/v1/reports/misplaced)"
        )
        sys.stderr.flush()
        run_server(settings, host, port)
