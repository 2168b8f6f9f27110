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


def backend_pids(url: str) -> list[int]:
    """The PostgreSQL backends connected to the benchmark's database (the server's pools)."""
    conninfo = make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)
    with psycopg.connect(conninfo, autocommit=True) as conn:
        rows = conn.execute(
            "SELECT pid FROM pg_stat_activity WHERE datname = current_database() AND pid <> pg_backend_pid()"
        ).fetchall()
    return [pid for (pid,) in rows]


def pids_cpu_s(pids: list[int]) -> dict[int, float]:
    """User + system CPU seconds of each process still alive (Linux /proc; the PostgreSQL server
    runs on this machine)."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except (FileNotFoundError, ProcessLookupError):
            continue
        out[pid] = (int(fields[11]) + int(fields[12])) / tick
    return out


def postgres_cpu_s(url: str, before: dict[int, float]) -> float:
    """CPU the database's backends spent since ``before``; a backend that connected since counts whole."""
    after = pids_cpu_s(backend_pids(url))
    return sum(cpu - before.get(pid, 0.0) for pid, cpu in after.items())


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


def wrk_run(wrk, base, url, server_pid, args, token, name, delay_ms):  # type: ignore[no-untyped-def]
    """One wrk run (warm-up, then measured), with the server's and PostgreSQL's CPU over it."""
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
    log(f"{name}: measuring {args.duration} s at {args.connections} connections, think time {delay_ms} ms")
    cpu_before, load_before = process_tree_cpu_s(server_pid), load_average()
    pg_before = pids_cpu_s(backend_pids(url))
    out = subprocess.run(
        [wrk, "-t2", f"-c{args.connections}", f"-d{args.duration}s", "--latency", "-s", script.name, base],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    pg_s, server_s = postgres_cpu_s(url, pg_before), process_tree_cpu_s(server_pid) - cpu_before
    print(out)
    r = parse_wrk(out)
    n = r["requests"] or float("nan")
    r["cpu_ms"] = 1000.0 * server_s / n
    r["pg_cpu_ms"] = 1000.0 * pg_s / n
    r["load"] = f"{load_before} / {load_average()}"
    r["think_ms"] = delay_ms
    return r


def batch_keys(n_items: int, size: int) -> dict[str, list[list[str]]]:
    """Draws of ``size`` ids: known items, ids no item has, and half of each."""
    rng = random.Random(11)

    def known() -> list[str]:
        return [item_id(i) for i in rng.sample(range(1, n_items + 1), size)]

    def unknown() -> list[str]:
        return [f"NOPE-{i:07d}" for i in rng.sample(range(1, 10 * n_items), size)]

    draws = 64
    return {
        "known": [known() for _ in range(draws)],
        "unknown": [unknown() for _ in range(draws)],
        "mixed": [known()[: size // 2] + unknown()[size // 2 :] for _ in range(draws)],
    }


def time_batches(
    base: str, token: str, draws: list[list[str]], repeats: int, url: str, server_pid: int
) -> dict[str, float]:
    """Median and slowest client time of ``repeats`` batch requests (after two warm-up ones), and
    the server's and PostgreSQL's CPU per request over them."""
    headers = {"Authorization": f"Bearer {token}"}
    times_ms, located, not_found = [], 0, 0
    with httpx.Client(base_url=base, headers=headers, timeout=60) as client:
        for ids in draws[:2]:
            client.post("/v1/locations/batch", json={"ids": ids}).raise_for_status()
        cpu_before, pg_before = process_tree_cpu_s(server_pid), pids_cpu_s(backend_pids(url))
        for ids in draws[2 : 2 + repeats]:
            started = time.perf_counter()
            response = client.post("/v1/locations/batch", json={"ids": ids})
            body = response.json()
            times_ms.append(1000.0 * (time.perf_counter() - started))
            response.raise_for_status()
            located, not_found = len(body["locations"]), len(body["not_found"])
        cpu_s = process_tree_cpu_s(server_pid) - cpu_before + postgres_cpu_s(url, pg_before)
    times_ms.sort()
    return {
        "p50_ms": times_ms[len(times_ms) // 2],
        "max_ms": times_ms[-1],
        "located": located,
        "not_found": not_found,
        "cpu_ms": 1000.0 * cpu_s / repeats,
    }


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
    parser.add_argument("--batch-size", type=int, default=1000, help="ids per batch request")
    parser.add_argument("--batch-repeats", type=int, default=20, help="batch requests timed per kind")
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
            runs[name] = wrk_run(wrk, base, url, server.pid, args, token, name, delay_ms)
        batches = {
            kind: time_batches(base, token, keys, args.batch_repeats, url, server.pid)
            for kind, keys in batch_keys(args.items, args.batch_size).items()
        }
    finally:
        server.terminate()
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
    paced, saturated = runs["paced"], runs["saturated"]
    ok = all(r["non_2xx"] == 0 and r["socket_errors"] == 0 for r in runs.values())
    worst_cpu_ms = max(r["cpu_ms"] + r["pg_cpu_ms"] for r in runs.values())
    worst_batch_ms = max(b["p50_ms"] for b in batches.values())
    targets = [
        ("paced run p99 <= 5 ms", paced.get("p99_ms", 1e9) <= 5.0),
        ("saturated run >= 2,000 requests/s", saturated["rps"] >= 2000),
        ("server CPU per request, PostgreSQL's included, <= 0.4 ms", worst_cpu_ms <= 0.4),
        (f"{args.batch_size:,}-id batch <= 50 ms (median)", worst_batch_ms <= 50.0),
    ]

    def row(name: str, r: dict) -> str:  # type: ignore[type-arg]
        return (
            f"| {name} | {r['think_ms']} | {r.get('p50_ms', float('nan')):.2f} | {r.get('p90_ms', float('nan')):.2f} | "
            f"{r.get('p99_ms', float('nan')):.2f} | {r['rps']:.0f} | {r['requests']:.0f} | "
            f"{r['non_2xx'] + r['socket_errors']:.0f} | {r['cpu_ms']:.3f} | {r['pg_cpu_ms']:.3f} | "
            f"**{r['cpu_ms'] + r['pg_cpu_ms']:.3f}** | {r['load']} |"
        )

    def batch_row(kind: str, b: dict) -> str:  # type: ignore[type-arg]
        return (
            f"| {kind} | {args.batch_size} | {b['p50_ms']:.1f} | {b['max_ms']:.1f} | {b['located']} | "
            f"{b['not_found']} | {b['cpu_ms']:.1f} |"
        )

    verdicts = "\n".join(f"- {what}: **{'met' if met else 'NOT met'}**" for what, met in targets)
    table = f"""Command: `.venv/bin/python tests/benchmarks/bench_fetch.py --items {args.items} --connections {args.connections} --duration {args.duration} --processes {args.processes} --think-ms {args.think_ms}`

`GET /v1/locations/{{item_id}}` for uniformly random items (with a `read` token); {args.items:,} items positioned in
PostgreSQL (bulk-loaded with COPY); `shelfscan serve --processes {args.processes}` on 127.0.0.1; load from wrk
(2 threads, {args.connections} connections = clients, {args.duration} s after a 5 s warm-up), all on the same
{os.cpu_count()}-core machine; measured {datetime.now(UTC):%Y-%m-%d %H:%M} UTC.

- **paced**: each client waits {args.think_ms} ms before each request (think time, not counted in the latency), so 50
  clients ask for about 1,000 requests/s: the latency a picking robot sees at that load.
- **saturated**: no think time; each client sends its next request as soon as the answer arrives, so requests/s is
  the most the server delivers and the latency is mostly queueing (Little's law: clients / throughput).

| run | think time (ms) | p50 (ms) | p90 (ms) | p99 (ms) | requests/s | requests | errors | server CPU per request (ms) | PostgreSQL CPU per request (ms) | both (ms) | load avg before / after |
|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|
{row("paced", paced)}
{row("saturated", saturated)}

`POST /v1/locations/batch` with {args.batch_size:,} ids, one request at a time on one connection, {args.batch_repeats}
times each (a fresh random draw every time); the time is the client's, request sent to answer parsed:

| ids | per request | median (ms) | slowest (ms) | located | not found | server + PostgreSQL CPU per request (ms) |
|---|---:|---:|---:|---:|---:|---:|
{batch_row("known (random item ids)", batches["known"])}
{batch_row("unknown (ids no item has)", batches["unknown"])}
{batch_row("mixed (half known, half unknown)", batches["mixed"])}

Targets:
{verdicts}

Server CPU counts both server processes (user + system, from /proc), not wrk. PostgreSQL's CPU is the user +
system time, from /proc/<pid>/stat, of the backends connected to the benchmark's database (pg_stat_activity)
before and after the run: the server's pooled connections, which stay open through it; the postmaster's own
background processes (WAL writer, checkpointer) are not counted, and a read-only run hardly wakes them. The load
average is the 1-minute one of the whole machine: above {os.cpu_count()} it means other work competed for the
cores during the run, and the latencies include that wait.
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
