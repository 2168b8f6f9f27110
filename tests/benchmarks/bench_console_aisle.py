"""How long one aisle's console page takes to serve, on the warehouse preset's layout.

    .venv/bin/python tests/benchmarks/bench_console_aisle.py                   # warehouse, seeds once
    .venv/bin/python tests/benchmarks/bench_console_aisle.py --preset aisle --requests 20

Seeding (once per ``--db``; skipped when the file already holds the preset's items): the preset's
scene is built exactly as ``shelfscan simulate`` builds it (the layout: slots, items, tags), and
imported with ``import_layout``. Each item then gets one estimate from one pass at its true
position plus Gaussian noise with a per-axis sigma drawn around 8 cm (log-normal), and
``refresh_positions`` makes the current positions and the slot decisions (in place / misplaced /
uncertain) with the service's own code. The reads themselves are not simulated or localized
(10^7 reads): the page reads only the layout and the positions, so their size is what matters.

Then a real ``shelfscan serve`` on that SQLite file is asked, with a console session cookie, for
``/console/aisles/{id}`` of ``--aisles`` aisles spread over the site, ``--requests`` times each
after one warm-up request, one at a time; the table (latency percentiles, page size, items drawn)
goes into the ``console-aisle`` block of docs/console.md. Not part of pytest.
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


def log(message: str) -> None:
    print(f"bench_console_aisle: {message}", file=sys.stderr, flush=True)


def seed(db_url: str, preset: str, seed_value: int) -> dict:
    import shelfscan.models  # noqa: F401  (every table)
    from shelfscan.db.engine import open_engine, session_scope
    from shelfscan.estimates.models import ItemEstimate
    from shelfscan.inventory.positions import refresh_positions
    from shelfscan.passes.models import Pass
    from shelfscan.sim.presets import get_preset
    from shelfscan.sim.run import preset_config
    from shelfscan.sites.models import Item
    from shelfscan.sites.service import import_layout
    from sqlalchemy import func, insert, select

    engine = open_engine(db_url)
    with session_scope(engine) as session:
        have = session.scalar(select(func.count()).select_from(Item))
    started = time.perf_counter()
    config = preset_config(preset)
    scene = get_preset(preset).build(config, np.random.default_rng([seed_value, 1]), seed_value)
    if have == len(scene.layout["items"]):
        log(f"{db_url} already holds the {preset} preset's {have} items: not seeding")
        engine.dispose()
        return {"items": have, "slots": len(scene.layout["slots"])}
    log(
        f"scene built in {time.perf_counter() - started:.0f} s: {len(scene.layout['slots'])} slots, {len(scene.layout['items'])} items"
    )
    counts = import_layout(engine, scene.layout, source_name=f"{preset}-layout.json")
    log(f"layout imported: {counts}")
    rng = np.random.default_rng([seed_value, 99])
    t0 = datetime(2025, 12, 13, tzinfo=UTC)
    with session_scope(engine) as session:
        stored = Pass(
            pass_id=f"BENCH-{preset}-{seed_value}",
            robot_id="bench",
            site_id=scene.layout["site_id"],
            started_at=t0,
            ended_at=t0 + timedelta(hours=2),
            source_sha256=f"{preset}-{seed_value}".ljust(64, "0"),
            source_name="bench",
            source_format="mcap",
        )
        session.add(stored)
        session.flush()
        pk_of = dict(session.execute(select(Item.item_id, Item.id)).all())
        ids = sorted(scene.truth_items)
        truth = np.array([scene.truth_items[i]["position_m"] for i in ids])
        sigma = NOISE_SIGMA_M * rng.lognormal(0.0, 0.4, size=truth.shape)
        found = truth + rng.normal(size=truth.shape) * sigma
        rows = [
            {
                "pass_pk": stored.id,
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
        ]
        for start in range(0, len(rows), CHUNK):
            session.execute(insert(ItemEstimate), rows[start : start + CHUNK])
        log(f"{len(rows)} estimates stored; refreshing positions")
        placed = refresh_positions(session, pass_pk=stored.id)
    log(f"{placed} positions in {time.perf_counter() - started:.0f} s")
    engine.dispose()
    return {"items": len(ids), "slots": len(scene.layout["slots"])}


def measure(db_url: str, aisles: int, requests: int) -> dict:
    import shelfscan.models  # noqa: F401
    from shelfscan.auth.service import create_token
    from shelfscan.db.engine import open_engine, session_scope
    from shelfscan.inventory.aisle import aisle_ids

    from tests.api.api_server import start_server, stop_server

    engine = open_engine(db_url)
    with session_scope(engine) as session:
        token = create_token(session, ["read"], name="bench-console")[0]
        every = aisle_ids(session)
    engine.dispose()
    chosen = [every[i] for i in np.linspace(0, len(every) - 1, min(aisles, len(every))).round().astype(int)]
    log_path = Path(tempfile.mkdtemp()) / "serve.log"
    server = start_server(
        db_url, log_path, env={"SHELFSCAN_TOKEN_CACHE_S": "60", "SHELFSCAN_ACCESS_LOG": "false"}
    )
    latencies_ms: list[float] = []
    sizes, drawn = [], []
    try:
        with httpx.Client(
            base_url=server.base_url, cookies={"shelfscan_console": token}, timeout=60
        ) as client:
            for aisle in chosen:
                first = client.get(f"/console/aisles/{aisle}")
                assert first.status_code == 200, first.text[:500]
                sizes.append(len(first.content))
                drawn.append(first.text.count('class="item status-'))
                for _ in range(requests):
                    t = time.perf_counter()
                    response = client.get(f"/console/aisles/{aisle}")
                    latencies_ms.append((time.perf_counter() - t) * 1000)
                    assert response.status_code == 200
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
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--preset", default="warehouse", choices=["warehouse", "aisle"])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--db", type=Path, default=None, help="SQLite file (default: one per preset in the temp folder)"
    )
    parser.add_argument("--aisles", type=int, default=10)
    parser.add_argument("--requests", type=int, default=20)
    parser.add_argument(
        "--no-docs", action="store_true", help="print the table, do not write docs/console.md"
    )
    args = parser.parse_args()
    db = args.db or Path(tempfile.gettempdir()) / f"shelfscan-bench-console-{args.preset}-{args.seed}.db"
    db_url = f"sqlite:///{db}"
    sizes = seed(db_url, args.preset, args.seed)
    result = measure(db_url, args.aisles, args.requests)
    command = (
        "`.venv/bin/python tests/benchmarks/bench_console_aisle.py"
        + (f" --preset {args.preset}" if args.preset != "warehouse" else "")
        + (f" --aisles {args.aisles}" if args.aisles != 10 else "")
        + (f" --requests {args.requests}" if args.requests != 20 else "")
        + "`"
    )
    when = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    table = f"""Command: {command} (SQLite, one `shelfscan serve` process, requests one at a time; {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}, run {when}).

| preset | slots | items | aisles (measured) | items drawn per aisle | page (KiB) | requests | p50 (ms) | p95 (ms) | p99 (ms) | max (ms) |
|---|---|---|---|---|---|---|---|---|---|---|
| {args.preset} | {sizes["slots"]:,} | {sizes["items"]:,} | {result["aisles_total"]} ({result["aisles_measured"]}) | {result["items_drawn"]:.0f} | {result["page_kib"]:.0f} | {result["requests"]} | {result["p50_ms"]:.1f} | {result["p95_ms"]:.1f} | {result["p99_ms"]:.1f} | {result["max_ms"]:.1f} |
"""
    print(json.dumps({**sizes, **result}, default=float))
    print(table)
    if not args.no_docs:
        replace_block("console.md", f"console-aisle-{args.preset}", table)


if __name__ == "__main__":
    main()
