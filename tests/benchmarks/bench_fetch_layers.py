"""Where a fetch's CPU goes, layer by layer: the profile behind the fetch block of docs/benchmarks.md.

    .venv/bin/python tests/benchmarks/bench_fetch_layers.py --database shelfscan_bench

On the database bench_fetch.py seeded (10^6 items), it measures

1. the PostgreSQL backend's CPU per statement, one connection, prepared by psycopg: ``SELECT 1``
   (the protocol alone), a key lookup in one table, and the fetch-location statement (five
   tables) - what a precomputed row per item could save at most;
2. the CPU per ``GET /v1/locations/{item_id}`` through the whole ASGI app (middleware, routing,
   auth, the async PostgreSQL lane, JSON) called in-process, 20 requests in flight, without an
   HTTP server: the server's CPU per request in bench_fetch.py minus this is the HTTP layer's
   (uvicorn's protocol, its parser, the socket calls); again without the access log, and with the
   database's answer stubbed out (what the app itself costs).

Prints a table; writes nothing. Not part of pytest.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import random
import sys
import time
from pathlib import Path

import psycopg
from sqlalchemy.engine import make_url

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_fetch import backend_pids, make_token, pids_cpu_s, postgres_cpu_s


def statement_costs(url: str, n: int) -> list[tuple[str, float, float]]:
    """(statement, PostgreSQL CPU us, client CPU us) per execution, on one autocommit connection."""
    from shelfscan.inventory.fetch_pg import compile_for_postgresql
    from shelfscan.inventory.locate import BY_ITEM_ID

    conninfo = make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)
    rng = random.Random(5)

    def key() -> dict[str, str]:
        return {"key": f"ITEM-{rng.randint(1, 1_000_000):07d}"}

    statements = [
        ("SELECT 1", "SELECT 1", lambda: None),
        ("one table: items by item_id", "SELECT id FROM items WHERE item_id = %(key)s", key),
        ("fetch-location (five tables)", compile_for_postgresql(BY_ITEM_ID), key),
    ]
    out = []
    with psycopg.connect(conninfo, autocommit=True) as conn:
        pid = conn.info.backend_pid
        for name, sql, params in statements:
            for _ in range(50):  # past psycopg's prepare threshold and into the cache
                conn.execute(sql, params()).fetchall()
            pg0, c0 = pids_cpu_s([pid])[pid], time.process_time()
            for _ in range(n):
                conn.execute(sql, params()).fetchall()
            pg1, c1 = pids_cpu_s([pid])[pid], time.process_time()
            out.append((name, 1e6 * (pg1 - pg0) / n, 1e6 * (c1 - c0) / n))
    return out


async def asgi_costs(
    url: str, token: str, n: int, *, access_log: bool = True, stub_database: bool = False, in_flight: int = 20
) -> tuple[float, float]:
    """(server CPU us, PostgreSQL CPU us) per fetch through the ASGI app, no HTTP server.

    ``stub_database``: the PostgreSQL lane answers every fetch with one row it fetched before,
    leaving the app's own CPU (middleware, routing, auth, JSON).
    """
    os.environ.update({"SHELFSCAN_DATABASE_URL": url, "SHELFSCAN_SERVE_WORKER": "false"})
    from shelfscan.api.app import create_app
    from shelfscan.config import get_settings
    from shelfscan.observability.logging import configure

    settings = get_settings().model_copy(update={"access_log": access_log})
    configure(settings.log_level)
    app = create_app(settings)
    rng = random.Random(6)
    statuses: list[int] = []

    async def fetch() -> None:
        path = f"/v1/locations/ITEM-{rng.randint(1, 1_000_000):07d}"
        scope = {
            "type": "http",
            "asgi": {"version": "3.0"},
            "http_version": "1.1",
            "method": "GET",
            "scheme": "http",
            "path": path,
            "raw_path": path.encode(),
            "query_string": b"",
            "root_path": "",
            "headers": [(b"host", b"bench"), (b"authorization", f"Bearer {token}".encode())],
            "client": ("127.0.0.1", 1),
            "server": ("127.0.0.1", 80),
            "state": {},
        }

        async def receive() -> dict[str, object]:
            return {"type": "http.request", "body": b"", "more_body": False}

        async def send(message: dict[str, object]) -> None:
            if message["type"] == "http.response.start":
                statuses.append(message["status"])  # type: ignore[arg-type]

        await app(scope, receive, send)

    async def client(count: int) -> None:
        for _ in range(count):
            await fetch()

    async with app.router.lifespan_context(app):
        if stub_database:
            row = await app.state.locator.fetch("ITEM-0000001")

            async def fixed(key: str) -> dict[str, object]:
                return row

            app.state.locator.fetch = fixed
        await asyncio.gather(*(client(20) for _ in range(in_flight)))  # connections open, statements prepared
        statuses.clear()
        pg0, c0 = pids_cpu_s(backend_pids(url)), time.process_time()
        await asyncio.gather(*(client(n // in_flight) for _ in range(in_flight)))
        cpu_s, pg_s = time.process_time() - c0, postgres_cpu_s(url, pg0)
    if set(statuses) != {200}:
        raise SystemExit(f"some fetches failed: statuses {sorted(set(statuses))}")
    return 1e6 * cpu_s / len(statuses), 1e6 * pg_s / len(statuses)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--pg",
        default=os.environ.get(
            "SHELFSCAN_TEST_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
        ),
    )
    parser.add_argument("--database", default="shelfscan_bench", help="seeded by bench_fetch.py")
    parser.add_argument("-n", type=int, default=5000, help="executions / requests per measurement")
    args = parser.parse_args()
    url = make_url(args.pg).set(database=args.database).render_as_string(hide_password=False)
    load_before = Path("/proc/loadavg").read_text().split()[0]
    print("| layer | PostgreSQL CPU per call (us) | client / server CPU per call (us) |")
    print("|---|---:|---:|")
    for name, pg_us, client_us in statement_costs(url, args.n):
        print(f"| statement: {name} | {pg_us:.0f} | {client_us:.0f} (psycopg, sync) |")
    token = make_token(url)
    for label, options in (
        ("whole fetch", {}),
        ("access log off", {"access_log": False}),
        ("database answer stubbed (the app alone)", {"stub_database": True}),
        ("database stubbed, access log off", {"stub_database": True, "access_log": False}),
    ):
        server_us, pg_us = asyncio.run(asgi_costs(url, token, args.n, **options))  # type: ignore[arg-type]
        print(
            f"| ASGI app, no HTTP server, GET /v1/locations/{{item_id}}: {label} | {pg_us:.0f} | {server_us:.0f} |"
        )
    print(f"\nload average before / after: {load_before} / {Path('/proc/loadavg').read_text().split()[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
