"""How long one aisle's console page takes to serve, on the warehouse preset's layout.

    .venv/bin/python tests/benchmarks/bench_console_aisle.py                   # warehouse, seeds once
    .venv/bin/python tests/benchmarks/bench_console_aisle.py --preset aisle --requests 20
    .venv/bin/python tests/benchmarks/bench_console_aisle.py \
        --db postgresql+psycopg://postgres@127.0.0.1:5432/DBNAME          # an empty PG database

Seeding (once per ``--db``; skipped when the database already holds the preset's items and its
coverage): the preset's scene is built exactly as ``shelfscan simulate`` builds it (the layout:
slots, items, tags), and imported with ``import_layout``. Each item but a few (``UNLOCATED_SHARE``)
then gets one estimate from the newest of three passes at its true position plus Gaussian noise
with a per-axis sigma drawn around 8 cm (log-normal), and ``refresh_positions`` makes the current
positions and the slot decisions (in place / misplaced / uncertain) with the service's own code.
Each of the three passes has a coverage record for every slot (``slot_coverage``: covered but for
``UNCOVERED_SHARE`` of the slots, drawn per pass; the reads of every tag of the slot's items, none
for the items left unlocated), so the page pays for the coverage states it shows (unread, missing,
not covered). The reads themselves are not simulated or localized (10^7 reads): the page reads
only the layout, the positions and the coverage, so their size is what matters.

Then a real ``shelfscan serve`` on that SQLite file is asked, with a console session cookie, for
``/console/aisles/{id}`` of ``--aisles`` aisles spread over the site, ``--requests`` times each
after one warm-up request, one at a time; the table (latency percentiles, page size, items drawn)
goes into the ``console-aisle`` block of docs/console.md. Beside the latencies, the CPU time the
server process spent per request (user + system, from ``/proc/PID/stat`` before and after the timed
requests) and the load average over the run: the machine may be shared. On PostgreSQL the tables
are ANALYZEd first (autovacuum's work on a production server). Not part of pytest.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import httpx
import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(REPO))
from _report import replace_block

NOISE_SIGMA_M = 0.08
CHUNK = 5000
#: items given no estimate (never located: unread, missing or not covered by coverage)
UNLOCATED_SHARE = 0.03
#: slots a pass did not cover, drawn per pass
UNCOVERED_SHARE = 0.05
#: passes with coverage, a day apart; the newest also located the items
COVERAGE_PASSES = 3


def log(message: str) -> None:
    print(f"bench_console_aisle: {message}", file=sys.stderr, flush=True)


def seed(db_url: str, preset: str, seed_value: int) -> dict:
    import shelfscan.models  # noqa: F401  (every table)
    from shelfscan.coverage.models import SlotCoverage
    from shelfscan.db.engine import open_engine, session_scope
    from shelfscan.estimates.models import ItemEstimate
    from shelfscan.inventory.positions import refresh_positions
    from shelfscan.passes.models import Pass
    from shelfscan.sim.presets import get_preset
    from shelfscan.sim.run import preset_config
    from shelfscan.sites.models import Item, Slot, Tag
    from shelfscan.sites.service import import_layout
    from sqlalchemy import func, insert, select

    engine = open_engine(db_url)
    with session_scope(engine) as session:
        have = session.scalar(select(func.count()).select_from(Item))
        have_coverage = session.scalar(select(func.count()).select_from(SlotCoverage))
    started = time.perf_counter()
    config = preset_config(preset)
    scene = get_preset(preset).build(config, np.random.default_rng([seed_value, 1]), seed_value)
    if have == len(scene.layout["items"]) and have_coverage:
        log(f"{db_url} already holds the {preset} preset's {have} items and their coverage: not seeding")
        engine.dispose()
        return {"items": have, "slots": len(scene.layout["slots"])}
    if have:
        raise SystemExit(f"{db_url} holds {have} items but not this benchmark's data: give an empty --db")
    log(
        f"scene built in {time.perf_counter() - started:.0f} s: {len(scene.layout['slots'])} slots, {len(scene.layout['items'])} items"
    )
    counts = import_layout(engine, scene.layout, source_name=f"{preset}-layout.json")
    log(f"layout imported: {counts}")
    rng = np.random.default_rng([seed_value, 99])
    t0 = datetime(2025, 12, 13, tzinfo=UTC)
    with session_scope(engine) as session:
        passes = []
        for k in range(COVERAGE_PASSES):
            start = t0 - timedelta(days=COVERAGE_PASSES - 1 - k)
            passes.append(
                Pass(
                    pass_id=f"BENCH-{preset}-{seed_value}-{k + 1}",
                    robot_id="bench",
                    site_id=scene.layout["site_id"],
                    started_at=start,
                    ended_at=start + timedelta(hours=2),
                    source_sha256=f"{preset}-{seed_value}-{k}".ljust(64, "0"),
                    source_name="bench",
                    source_format="mcap",
                )
            )
        session.add_all(passes)
        session.flush()
        newest = passes[-1]
        pk_of = dict(session.execute(select(Item.item_id, Item.id)).all())
        ids = sorted(scene.truth_items)
        unlocated = set(np.array(ids)[rng.random(len(ids)) < UNLOCATED_SHARE].tolist())
        truth = np.array([scene.truth_items[i]["position_m"] for i in ids])
        sigma = NOISE_SIGMA_M * rng.lognormal(0.0, 0.4, size=truth.shape)
        found = truth + rng.normal(size=truth.shape) * sigma
        rows = [
            {
                "pass_pk": newest.id,
                "plugin": "bench",
                "plugin_version": "0",
                "params_hash": "0" * 64,
                "item_pk": pk_of[item_id],
                "x_m": float(p[0]),
                "y_m": float(p[1]),
                "z_m": float(p[2]),
                "sigma_x_m": float(s[0]),
                "sigma_y_m": float(s[1]),
                "sigma_z_m": float(s[2]),
                "quality": "good",
                "tags_used": 1,
                "observed_at": t0 + timedelta(seconds=i * 0.05),
                "created_at": t0,
            }
            for i, (item_id, p, s) in enumerate(zip(ids, found, sigma, strict=True))
            if item_id not in unlocated
        ]
        for start in range(0, len(rows), CHUNK):
            session.execute(insert(ItemEstimate), rows[start : start + CHUNK])
        log(f"{len(rows)} estimates stored ({len(unlocated)} items left unlocated); refreshing positions")
        placed = refresh_positions(session, pass_pk=newest.id)
        # every tag of a slot's items, with the reads a pass gave it (none for the unlocated)
        tags_of_slot: dict[int, dict[str, int]] = {}
        for slot_pk, item_id, epc in session.execute(
            select(Item.slot_pk, Item.item_id, Tag.epc)
            .join(Tag, Tag.item_pk == Item.id)
            .where(Item.slot_pk.is_not(None))
        ):
            tags_of_slot.setdefault(slot_pk, {})[epc] = 0 if item_id in unlocated else 1
        slot_pks = session.scalars(select(Slot.id).order_by(Slot.id)).all()
        for stored in passes:
            covered = rng.random(len(slot_pks)) >= UNCOVERED_SHARE
            reads = rng.integers(1, 40, size=len(slot_pks))
            coverage_rows = [
                {
                    "pass_pk": stored.id,
                    "slot_pk": slot_pk,
                    "covered": bool(c),
                    "suspicious": False,
                    "poses_in_beam": 12 if c else 0,
                    "nearest_range_m": 0.9 if c else None,
                    "nearest_off_axis_deg": 8.0 if c else None,
                    "reads_per_tag": {e: int(r) * n for e, n in tags_of_slot.get(slot_pk, {}).items()},
                    "tags_read": sum(1 for n in tags_of_slot.get(slot_pk, {}).values() if n),
                    "range_m": 2.2,
                    "beam_half_width_deg": 35.0,
                    "created_at": stored.ended_at,
                }
                for slot_pk, c, r in zip(slot_pks, covered, reads, strict=True)
            ]
            for start in range(0, len(coverage_rows), CHUNK):
                session.execute(insert(SlotCoverage), coverage_rows[start : start + CHUNK])
        log(f"coverage of {len(slot_pks)} slots in {len(passes)} passes stored")
    log(f"{placed} positions in {time.perf_counter() - started:.0f} s")
    engine.dispose()
    return {"items": len(ids), "slots": len(scene.layout["slots"])}


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (every thread) so far, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    # utime and stime are fields 14 and 15 of proc(5); the text after ")" starts at field 3
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure(db_url: str, aisles: int, requests: int) -> dict:
    import shelfscan.models  # noqa: F401
    from shelfscan.auth.service import create_token
    from shelfscan.db.engine import open_engine, session_scope
    from shelfscan.inventory.aisle import aisle_ids

    from tests.api.api_server import start_server, stop_server

    engine = open_engine(db_url)
    if engine.dialect.name == "postgresql":
        # the planner's statistics of the tables just filled: what autovacuum gathers on a
        # production server, and cannot where it is off (as on this test server) or has not run
        with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as connection:
            connection.exec_driver_sql("ANALYZE")
    with session_scope(engine) as session:
        token = create_token(session, ["read"], name="bench-console")[0]
        every = aisle_ids(session)
    engine.dispose()
    chosen = [every[i] for i in np.linspace(0, len(every) - 1, min(aisles, len(every))).round().astype(int)]
    log_path = Path(tempfile.mkdtemp()) / "serve.log"
    server = start_server(
        db_url,
        log_path,
        env={"SHELFSCAN_TOKEN_CACHE_S": "60", "SHELFSCAN_ACCESS_LOG": "false", "SHELFSCAN_JOB_POLL_S": "5"},
    )
    latencies_ms: list[float] = []
    sizes, drawn = [], []
    cpu_used_s = 0.0
    loads = [os.getloadavg()[0]]
    try:
        with httpx.Client(
            base_url=server.base_url, cookies={"shelfscan_console": token}, timeout=60
        ) as client:
            for aisle in chosen:
                first = client.get(f"/console/aisles/{aisle}")
                assert first.status_code == 200, first.text[:500]
                sizes.append(len(first.content))
                drawn.append(first.text.count('class="item status-'))
                cpu_before = cpu_s(server.process.pid)
                for _ in range(requests):
                    t = time.perf_counter()
                    response = client.get(f"/console/aisles/{aisle}")
                    latencies_ms.append((time.perf_counter() - t) * 1000)
                    assert response.status_code == 200
                cpu_used_s += cpu_s(server.process.pid) - cpu_before
                loads.append(os.getloadavg()[0])
    finally:
        stop_server(server)
    q = np.percentile(latencies_ms, [50, 95, 99])
    return {
        "aisles_total": len(every),
        "aisles_measured": len(chosen),
        "requests": len(latencies_ms),
        "p50_ms": q[0],
        "p95_ms": q[1],
        "p99_ms": q[2],
        "max_ms": max(latencies_ms),
        "mean_ms": statistics.fmean(latencies_ms),
        "page_kib": statistics.fmean(sizes) / 1024,
        "items_drawn": statistics.fmean(drawn),
        "cpu_ms": cpu_used_s * 1000 / len(latencies_ms),
        "load_min": min(loads),
        "load_max": max(loads),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--preset", default="warehouse", choices=["warehouse", "aisle"])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--db",
        default=None,
        help="a SQLite file or a database URL (default: a SQLite file per preset in the temp folder)",
    )
    parser.add_argument("--aisles", type=int, default=10)
    parser.add_argument("--requests", type=int, default=20)
    parser.add_argument(
        "--no-docs", action="store_true", help="print the table, do not write docs/console.md"
    )
    args = parser.parse_args()
    db = args.db or str(
        Path(tempfile.gettempdir()) / f"shelfscan-bench-console-{args.preset}-{args.seed}-coverage.db"
    )
    db_url = db if "://" in db else f"sqlite:///{db}"
    backend = "SQLite" if db_url.startswith("sqlite") else "PostgreSQL"
    sizes = seed(db_url, args.preset, args.seed)
    result = measure(db_url, args.aisles, args.requests)
    command = (
        "`.venv/bin/python tests/benchmarks/bench_console_aisle.py"
        + (f" --preset {args.preset}" if args.preset != "warehouse" else "")
        + (f" --aisles {args.aisles}" if args.aisles != 10 else "")
        + (f" --requests {args.requests}" if args.requests != 20 else "")
        + (" --db postgresql+psycopg://postgres@127.0.0.1:5432/DBNAME" if backend == "PostgreSQL" else "")
        + "`"
    )
    when = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    table = f"""Command: {command} ({backend}, one `shelfscan serve` process, requests one at a time; {os.cpu_count()} cores, load average {result["load_min"]:.1f}-{result["load_max"]:.1f} during the run, run {when}).

| preset | database | slots | items | aisles (measured) | items drawn per aisle | page (KiB) | requests | server CPU per request (ms) | p50 (ms) | p95 (ms) | p99 (ms) | max (ms) |
|---|---|---|---|---|---|---|---|---|---|---|---|---|
| {args.preset} | {backend} | {sizes["slots"]:,} | {sizes["items"]:,} | {result["aisles_total"]} ({result["aisles_measured"]}) | {result["items_drawn"]:.0f} | {result["page_kib"]:.0f} | {result["requests"]} | {result["cpu_ms"]:.1f} | {result["p50_ms"]:.1f} | {result["p95_ms"]:.1f} | {result["p99_ms"]:.1f} | {result["max_ms"]:.1f} |
"""
    print(json.dumps({**sizes, **result}, default=float))
    print(table)
    if not args.no_docs:
        suffix = "" if backend == "SQLite" else "-postgresql"
        replace_block("console.md", f"console-aisle-{args.preset}{suffix}", table)


if __name__ == "__main__":
    main()
