"""Fetch-location latency and throughput: 10^6 items in PostgreSQL, 50 concurrent clients, wrk.

    .venv/bin/python tests/benchmarks/bench_fetch.py            # seeds once, then measures
    .venv/bin/python tests/benchmarks/bench_fetch.py --items 100000 --duration 10

It (re)creates the database ``shelfscan_bench`` on the PostgreSQL server of ``--pg`` (seeding is
skipped when it already holds ``--items`` positioned items), bulk-loads slots, items, tags, a pass,
estimates and current positions with ``COPY``, starts ``shelfscan serve`` against it, drives
``GET /v1/locations/{item_id}`` for random items with wrk and writes the table into the ``fetch``
block of docs/benchmarks.md. Needs wrk (``apt-get install -y wrk``). Not part of pytest.
"""

from __future__ import annotations

import argparse
import io
import os
import random
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

import httpx
import psycopg
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _report import replace_block

ITEMS_PER_SLOT = 5
CHUNK = 100_000


def log(message: str) -> None:
    print(f"bench_fetch: {message}", file=sys.stderr, flush=True)


def item_id(i: int) -> str:
    return f"ITEM-{i:07d}"


def _copy(cur: psycopg.Cursor, table: str, columns: str, rows) -> None:  # type: ignore[no-untyped-def]
    with cur.copy(f"COPY {table} ({columns}) FROM STDIN") as copy:
        buf = io.StringIO()
        for n, row in enumerate(rows, 1):
            buf.write(row)
            if n % CHUNK == 0:
                copy.write(buf.getvalue())
                buf = io.StringIO()
        copy.write(buf.getvalue())


def seed(url: str, n_items: int) -> None:
    """Bulk-load ``n_items`` items, one tag and one estimate each, and their current positions."""
    n_slots = (n_items + ITEMS_PER_SLOT - 1) // ITEMS_PER_SLOT
    rng = random.Random(7)
    now = datetime.now(UTC).isoformat()
    conninfo = make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)
    with psycopg.connect(conninfo, autocommit=False) as conn, conn.cursor() as cur:
        cur.execute("INSERT INTO sites (id, site_id, updated_at) VALUES (1, 'bench', %s)", (now,))

        # Slots: aisles along x of 100 bays x 4 levels, each bay 1 m wide, 0.5 m deep, 0.4 m high.
        def slot_rows():  # type: ignore[no-untyped-def]
            for s in range(n_slots):
                aisle, rest = divmod(s, 400)
                bay, level = divmod(rest, 4)
                x0, y0, z0 = bay * 1.0, aisle * 3.0, level * 0.4
                yield (
                    f"{s + 1}\t1\tA{aisle:04d}-B{bay:03d}-L{level}\tA{aisle:04d}\t{x0}\t{y0}\t{z0}\t"
                    f"{x0 + 1.0}\t{y0 + 0.5}\t{z0 + 0.4}\n"
                )

        _copy(
            cur,
            "slots",
            "id, site_pk, slot_id, aisle_id, min_x_m, min_y_m, min_z_m, max_x_m, max_y_m, max_z_m",
            slot_rows(),
        )
        log(f"seeded {n_slots} slots")
        _copy(
            cur,
            "items",
            "id, site_pk, item_id, sku, slot_pk, dim_x_m, dim_y_m, dim_z_m",
            (
                f"{i}\t1\t{item_id(i)}\tSKU-{i % 997}\t{(i - 1) // ITEMS_PER_SLOT + 1}\t0.3\t0.2\t0.2\n"
                for i in range(1, n_items + 1)
            ),
        )
        _copy(
            cur,
            "tags",
            "id, epc, item_pk, offset_x_m, offset_y_m, offset_z_m",
            (f"{i}\tE280{i:020X}\t{i}\t0\t0\t0\n" for i in range(1, n_items + 1)),
        )
        log(f"seeded {n_items} items and tags")
        cur.execute(
            "INSERT INTO passes (id, pass_id, source_sha256, source_name, source_format, reads_stored, "
            "reads_rejected, rejected_reasons, tags_seen, status, created_at, started_at) VALUES "
            "(1, 'BENCH-P1', %s, 'bench', 'csv', 0, 0, '{}', 0, 'stored', %s, %s)",
            ("0" * 64, now, now),
        )

        positions = []
        for i in range(1, n_items + 1):
            s = (i - 1) // ITEMS_PER_SLOT
            aisle, rest = divmod(s, 400)
            bay, level = divmod(rest, 4)
            x, y, z = bay + rng.uniform(0.1, 0.9), aisle * 3.0 + 0.25, level * 0.4 + 0.1
            positions.append((x, y, z))

        _copy(
            cur,
            "item_estimates",
            "id, pass_pk, plugin, plugin_version, params_hash, item_pk, x_m, y_m, z_m, "
            "sigma_x_m, sigma_y_m, sigma_z_m, quality, tags_used, observed_at, created_at",
            (
                f"{i}\t1\tmrl\t0.1.0\th\t{i}\t{x:.4f}\t{y:.4f}\t{z:.4f}\t0.03\t0.04\t0.05\tgood\t1\t{now}\t{now}\n"
                for i, (x, y, z) in enumerate(positions, 1)
            ),
        )
        _copy(
            cur,
            "item_positions",
            "item_pk, x_m, y_m, z_m, sigma_x_m, sigma_y_m, sigma_z_m, approach_x, approach_y, "
            "approach_z, slot_pk, pass_pk, plugin, observed_at, passes_fused, distance_m, misplaced, confidence, "
            "updated_at",
            (
                f"{i}\t{x:.4f}\t{y:.4f}\t{z:.4f}\t0.03\t0.04\t0.05\t0\t-1\t0\t{(i - 1) // ITEMS_PER_SLOT + 1}\t1\tmrl\t"
                f"{now}\t1\t0\tf\t0\t{now}\n"
                for i, (x, y, z) in enumerate(positions, 1)
            ),
        )
        log(f"seeded {n_items} estimates and positions")
        for table in ("sites", "slots", "items", "tags", "passes", "item_estimates"):
            cur.execute(
                f"SELECT setval(pg_get_serial_sequence('{table}', 'id'), (SELECT max(id) FROM {table}))"
            )
        conn.commit()
        conn.autocommit = True
        cur.execute("VACUUM ANALYZE")


def prepare_database(pg: str, name: str, n_items: int) -> str:
    import shelfscan.models  # noqa: F401
    from shelfscan.db.engine import create
    from shelfscan.db.migrate import upgrade

    url = make_url(pg).set(database=name).render_as_string(hide_password=False)
    admin = create_engine(pg, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        exists = conn.scalar(text("SELECT 1 FROM pg_database WHERE datname = :n"), {"n": name})
    if exists:
        engine = create(url)
        try:
            with engine.connect() as conn:
                have = conn.scalar(text("SELECT count(*) FROM item_positions"))
        except Exception:
            have = -1
        engine.dispose()
        if have == n_items:
            log(f"reusing {name}: {have} positioned items")
            admin.dispose()
            return url
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE "{name}" WITH (FORCE)'))
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    admin.dispose()
    engine = create(url)
    upgrade(engine)
    engine.dispose()
    started = time.perf_counter()
    seed(url, n_items)
    log(f"seeded {n_items} items in {time.perf_counter() - started:.0f} s")
    return url


def make_token(url: str) -> str:
    from shelfscan.auth.service import create_token
    from shelfscan.db.engine import create, session_scope

    engine = create(url)
    with session_scope(engine) as session:
        token, _ = create_token(session, ["read"], name="bench")
    engine.dispose()
    return token


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


LUA = """
math.randomseed(%(seed)d)
local n = %(items)d
local headers = {["Authorization"] = "Bearer %(token)s"}
request = function()
  local path = string.format("/v1/locations/ITEM-%%07d", math.random(1, n))
  return wrk.format("GET", path, headers)
end
"""

#: Think time between a client's requests: wrk waits this long before each request and starts the
#: latency clock when the request is written, so the latency excludes it.
LUA_DELAY = """
delay = function()
  return %(delay_ms)d
end
"""


def process_tree_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process and its children (Linux /proc): the live ones, and
    those that exited and were waited for (``cutime``/``cstime``, e.g. an ingest's parse process)."""
    tick = os.sysconf("SC_CLK_TCK")
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
            total += sum(int(f) for f in fields[11:15]) / tick
            todo.extend(int(c) for c in Path(f"/proc/{p}/task/{p}/children").read_text().split())
        except (FileNotFoundError, ProcessLookupError, IndexError):
            continue
    return total


def load_average() -> str:
    try:
        return Path("/proc/loadavg").read_text().split()[0]
    except OSError:
        return "?"


def parse_wrk(out: str) -> dict[str, float]:
    def ms(value: str, unit: str) -> float:
        return float(value) * {"us": 0.001, "ms": 1.0, "s": 1000.0}[unit]

    result: dict[str, float] = {}
    for pct in ("50", "75", "90", "99"):
        m = re.search(rf"^\s+{pct}%\s+([\d.]+)(us|ms|s)\s*$", out, re.MULTILINE)
        if m:
            result[f"p{pct}_ms"] = ms(*m.groups())
    m = re.search(r"Requests/sec:\s+([\d.]+)", out)
    result["rps"] = float(m.group(1)) if m else float("nan")
    m = re.search(r"(\d+) requests in ([\d.]+)(s|m)", out)
    result["requests"] = float(m.group(1)) if m else float("nan")
    m = re.search(r"Non-2xx or 3xx responses: (\d+)", out)
    result["non_2xx"] = float(m.group(1)) if m else 0.0
    m = re.search(r"Socket errors: connect (\d+), read (\d+), write (\d+), timeout (\d+)", out)
    result["socket_errors"] = float(sum(int(g) for g in m.groups())) if m else 0.0
    return result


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
    parser.add_argument("--database", default="shelfscan_bench")
    parser.add_argument("--items", type=int, default=1_000_000)
    parser.add_argument("--connections", type=int, default=50)
    parser.add_argument("--duration", type=int, default=30, help="seconds of measured load")
    parser.add_argument("--processes", type=int, default=2, help="shelfscan serve --processes")
    parser.add_argument(
        "--think-ms",
        type=int,
        default=40,
        help="paced run: wait before each request (50 clients x 1/(40 ms + latency) ~ 1,000/s)",
    )
    parser.add_argument("--no-docs", action="store_true", help="do not write docs/benchmarks.md")
    args = parser.parse_args()

    wrk = shutil.which("wrk")
    if wrk is None:
        log("wrk is not installed: apt-get install -y wrk (Debian/Ubuntu), then rerun")
        return 2
    url = prepare_database(args.pg, args.database, args.items)
    token = make_token(url)
    port = free_port()
    env = {**os.environ, "SHELFSCAN_DATABASE_URL": url, "SHELFSCAN_SERVE_WORKER": "false"}
    server_log = tempfile.NamedTemporaryFile("w+", prefix="bench-serve-", suffix=".log", delete=False)
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "shelfscan.cli.main",
            "serve",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--processes",
            str(args.processes),
        ],
        env=env,
        stdout=server_log,
        stderr=subprocess.STDOUT,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                if httpx.get(f"{base}/readyz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline or server.poll() is not None:
                server_log.seek(0)
                log(f"server did not come up:\n{server_log.read()[-3000:]}")
                return 1
            time.sleep(0.3)
        probe = httpx.get(
            f"{base}/v1/locations/{item_id(args.items // 2)}", headers={"Authorization": f"Bearer {token}"}
        )
        if probe.status_code != 200:
            log(f"probe request failed: {probe.status_code} {probe.text}")
            return 1
        runs = {}
        for name, delay_ms in (("paced", args.think_ms), ("saturated", 0)):
            with tempfile.NamedTemporaryFile("w", suffix=".lua", delete=False) as script:
                script.write(LUA % {"seed": 42, "items": args.items, "token": token})
                if delay_ms:
                    script.write(LUA_DELAY % {"delay_ms": delay_ms})
            log(f"{name}: warm-up 5 s")
            subprocess.run(
                [wrk, "-t2", f"-c{args.connections}", "-d5s", "-s", script.name, base],
                check=True,
                capture_output=True,
            )
            log(
                f"{name}: measuring {args.duration} s at {args.connections} connections, think time {delay_ms} ms"
            )
            cpu_before, load_before = process_tree_cpu_s(server.pid), load_average()
            out = subprocess.run(
                [
                    wrk,
                    "-t2",
                    f"-c{args.connections}",
                    f"-d{args.duration}s",
                    "--latency",
                    "-s",
                    script.name,
                    base,
                ],
                check=True,
                capture_output=True,
                text=True,
            ).stdout
            print(out)
            r = parse_wrk(out)
            r["cpu_ms"] = (
                1000.0 * (process_tree_cpu_s(server.pid) - cpu_before) / r["requests"]
                if r["requests"]
                else float("nan")
            )
            r["load"] = f"{load_before} / {load_average()}"
            r["think_ms"] = delay_ms
            runs[name] = r
    finally:
        server.terminate()
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
    paced = runs["paced"]
    ok = all(r["non_2xx"] == 0 and r["socket_errors"] == 0 for r in runs.values())
    verdict = "met" if paced.get("p99_ms", 1e9) < 20 and paced["rps"] >= 1000 else "NOT met"

    def row(name: str, r: dict) -> str:  # type: ignore[type-arg]
        return (
            f"| {name} | {r['think_ms']} | {r.get('p50_ms', float('nan')):.2f} | {r.get('p90_ms', float('nan')):.2f} | "
            f"{r.get('p99_ms', float('nan')):.2f} | {r['rps']:.0f} | {r['requests']:.0f} | "
            f"{r['non_2xx'] + r['socket_errors']:.0f} | {r['cpu_ms']:.2f} | {r['load']} |"
        )

    table = f"""Command: `.venv/bin/python tests/benchmarks/bench_fetch.py --items {args.items} --connections {args.connections} --duration {args.duration} --processes {args.processes} --think-ms {args.think_ms}`

`GET /v1/locations/{{item_id}}` for uniformly random items (with a `read` token); {args.items:,} items positioned in
PostgreSQL (bulk-loaded with COPY); `shelfscan serve --processes {args.processes}` on 127.0.0.1; load from wrk
(2 threads, {args.connections} connections = clients, {args.duration} s after a 5 s warm-up), all on the same
{os.cpu_count()}-core machine; measured {datetime.now(UTC):%Y-%m-%d %H:%M} UTC.

- **paced**: each client waits {args.think_ms} ms before each request (think time, not counted in the latency), so 50
  clients ask for about 1,000 requests/s: the latency a picking robot sees at that load.
- **saturated**: no think time; each client sends its next request as soon as the answer arrives, so requests/s is
  the most the server delivers and the latency is mostly queueing (Little's law: clients / throughput).

| run | think time (ms) | p50 (ms) | p90 (ms) | p99 (ms) | requests/s | requests | errors | server CPU per request (ms) | load avg before / after |
|---|---:|---:|---:|---:|---:|---:|---:|---:|---|
{row("paced", runs["paced"])}
{row("saturated", runs["saturated"])}

Target (paced run: p99 under 20 ms at 1,000 requests/s or more): **{verdict}**.
Server CPU counts both server processes (user + system), not PostgreSQL or wrk. The load average is the 1-minute
one of the whole machine: above {os.cpu_count()} it means other work competed for the cores during the run, and
the latencies include that wait.
"""
    if not ok:
        table += "\nSome requests failed (non-2xx or socket errors): the numbers above are not valid.\n"
    if not args.no_docs:
        replace_block("benchmarks.md", "fetch", table)
        log("wrote the fetch block of docs/benchmarks.md")
    print(table)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
