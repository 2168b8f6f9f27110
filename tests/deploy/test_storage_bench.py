"""Bytes per stored read on SQLite and PostgreSQL, and how fast they load (docs/benchmarks.md, block ``storage``).

    .venv/bin/python -m pytest tests/deploy/test_storage_bench.py -m slow -s

Three passes, each ingested with the real ``shelfscan ingest`` into a fresh database of each kind:

- ``synthetic``: a 10^6-read CSV with the columns the simulator writes (boresight and channel
  index), 2,000 tags read at random all along the pass (the worst case for blocks: every tag in
  every ingest chunk);
- ``aisle``: ``shelfscan simulate aisle --seed 1`` (pass.mcap);
- ``night``: ``shelfscan simulate warehouse --seed 1 --set n_aisles=N`` with ``N`` from
  ``SHELFSCAN_BENCH_NIGHT_AISLES`` (default 12 of the preset's 123 aisles, about 10^6 reads: a
  reduced night; each aisle is driven alike, so the bytes per read hold for the whole night).

Measured: what the relations holding reads take, indexes and TOAST included (PostgreSQL:
``pg_table_size`` + ``pg_indexes_size``; SQLite: the ``dbstat`` pages), the whole database's
growth, and ``load_reads`` of the whole pass and of every eighth of its EPCs (what a shard loads),
best of three, wall and CPU. The synthetic pass is then pruned, and vacuumed. The layout is
detected (``read_blocks``, or the ``reads`` of revisions before 0010), so the same file measures
an older checkout.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _deploy_pg import drop_pg_database, new_pg_database, pg_url
from sqlalchemy import create_engine, inspect, text

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "benchmarks"))
from _report import replace_block

pytestmark = [pytest.mark.slow, pytest.mark.postgres]

N_READS = 1_000_000
N_TAGS = 2_000
NIGHT_AISLES = int(os.environ.get("SHELFSCAN_BENCH_NIGHT_AISLES", "12"))
WAREHOUSE_AISLES = 123  # the preset's n_aisles (docs/simulator.md)
PG_PREFIX = os.environ.get("SHELFSCAN_BENCH_PG_PREFIX", "storage")
COMMAND = ".venv/bin/python -m pytest tests/deploy/test_storage_bench.py -m slow -s"


def write_pass_csv(path: Path, n: int, n_tags: int, seed: int = 0) -> None:
    """A plausible pass: a robot at 0.1 m/s with two antennas, FCC hopping, tags 0.5-1.5 m away."""
    rng = np.random.default_rng(seed)
    t = 1_765_584_000.0 + np.sort(rng.uniform(0, n / 400.0, n))  # 400 reads/s
    port = rng.integers(1, 3, n)
    channel = ((t - t[0]) / 0.2).astype(int) % 50 + 1
    cols = {
        "timestamp_s": np.char.mod("%.6f", t),
        "epc": np.char.add("E28011606000020900", np.char.zfill(rng.integers(0, n_tags, n).astype(str), 6)),
        "antenna_port": port.astype(str),
        "phase_rad": np.char.mod("%.6f", rng.uniform(0, 2 * np.pi, n)),
        "rssi_dbm": np.char.mod("%.2f", np.round(rng.uniform(-80, -45, n) * 2) / 2),
        "frequency_hz": np.char.mod("%.1f", 902.75e6 + 0.5e6 * (channel - 1)),
        "antenna_x_m": np.char.mod("%.6f", 0.1 * (t - t[0])),
        "antenna_y_m": np.char.mod("%.6f", np.full(n, 0.25)),
        "antenna_z_m": np.char.mod("%.6f", np.where(port == 1, 0.5, 1.2)),
        "antenna_bx": np.full(n, "0.000000"),
        "antenna_by": np.full(n, "1.000000"),
        "antenna_bz": np.full(n, "0.000000"),
        "channel_index": channel.astype(str),
    }
    with path.open("w") as f:
        f.write(",".join(cols) + "\n")
        rows = np.column_stack(list(cols.values()))
        for start in range(0, n, 100_000):
            f.write("\n".join(",".join(r) for r in rows[start : start + 100_000]) + "\n")


def _relation(eng) -> str:  # type: ignore[no-untyped-def]
    return "read_blocks" if "read_blocks" in inspect(eng).get_table_names() else "reads"


def sqlite_sizes(url: str) -> dict[str, int]:
    eng = create_engine(url)
    rel = _relation(eng)
    with eng.connect() as c:
        c.execute(text("PRAGMA wal_checkpoint(TRUNCATE)"))
        rows = c.execute(
            text(
                "SELECT coalesce(m.tbl_name, d.name) AS tbl, m.type, sum(d.pgsize) FROM dbstat d "
                "LEFT JOIN sqlite_master m ON m.name = d.name GROUP BY d.name"
            )
        ).all()
        page_count = (
            c.execute(text("PRAGMA page_count")).scalar() * c.execute(text("PRAGMA page_size")).scalar()
        )
    eng.dispose()
    table = sum(s for tbl, typ, s in rows if tbl == rel and typ == "table")
    index = sum(s for tbl, typ, s in rows if tbl == rel and typ == "index")
    return {"table": table, "indexes": index, "database": page_count}


def pg_sizes(url: str) -> dict[str, int]:
    eng = create_engine(url)
    rel = _relation(eng)
    with eng.connect() as c:
        c.execute(text("ANALYZE"))
        table = c.execute(text(f"SELECT pg_table_size('{rel}')")).scalar()  # TOAST included
        index = c.execute(text(f"SELECT pg_indexes_size('{rel}')")).scalar()
        db = c.execute(text("SELECT pg_database_size(current_database())")).scalar()
    eng.dispose()
    return {"table": table, "indexes": index, "database": db}


def vacuum(url: str) -> None:
    """What an operator runs to hand the space back: ``VACUUM`` (SQLite) / ``VACUUM <table>`` (PostgreSQL)."""
    eng = create_engine(url, isolation_level="AUTOCOMMIT")
    rel = _relation(eng)
    with eng.connect() as c:
        c.execute(text("VACUUM" if url.startswith("sqlite") else f"VACUUM {rel}"))
    eng.dispose()


def shelfscan(url: str | None, *args: str) -> dict:
    db = ["--db", url] if url else []
    proc = subprocess.run(
        [sys.executable, "-m", "shelfscan.cli.main", *db, *args],
        capture_output=True,
        text=True,
        timeout=3600,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def _timed(fn, repeat: int = 3) -> tuple[float, float, object]:  # type: ignore[no-untyped-def]
    """Best of ``repeat``: (wall s, CPU s of this process, result)."""
    best = None
    for _ in range(repeat):
        wall, cpu = time.perf_counter(), time.process_time()
        result = fn()
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        if best is None or wall < best[0]:
            best = (wall, cpu, result)
    return best  # type: ignore[return-value]


def load_speed(url: str, pass_id: str) -> dict[str, float]:
    from shelfscan.passes.reads import load_reads

    eng = create_engine(url)
    with eng.connect() as c:
        pass_pk = c.execute(text("SELECT id FROM passes WHERE pass_id = :p"), {"p": pass_id}).scalar()
    wall, cpu, table = _timed(lambda: load_reads(eng, pass_pk))
    shard = np.unique(table["epc"])[::8].tolist()  # type: ignore[index]
    s_wall, s_cpu, sub = _timed(lambda: load_reads(eng, pass_pk, shard))
    eng.dispose()
    return {
        "load_s": wall,
        "load_cpu_s": cpu,
        "shard_s": s_wall,
        "shard_cpu_s": s_cpu,
        "shard_reads": int(sub["t_s"].size),  # type: ignore[index]
    }


def measure(url: str, sizes, source: Path, *, prune: bool) -> dict:  # type: ignore[no-untyped-def]
    shelfscan(url, "migrate")
    before = sizes(url)
    out = shelfscan(url, "ingest", str(source))
    n = out["reads_stored"]
    after = sizes(url)
    result = {
        "reads": n,
        "table_mib": (after["table"] - before["table"]) / 2**20,
        "indexes_mib": (after["indexes"] - before["indexes"]) / 2**20,
        "bytes_per_read": (after["table"] + after["indexes"] - before["table"] - before["indexes"]) / n,
        "database_bytes_per_read": (after["database"] - before["database"]) / n,
        **load_speed(url, out["pass_id"]),
    }
    if prune:
        shelfscan(url, "prune", "--older-than", "0s")
        pruned = sizes(url)
        vacuum(url)
        vacuumed = sizes(url)
        per_m = lambda a: (a["database"] - before["database"]) * 1e6 / n / 2**20
        result.update(
            database_mib_per_m=per_m(after), after_prune=per_m(pruned), after_vacuum=per_m(vacuumed)
        )
    return result


def passes(tmp_path: Path) -> dict[str, Path]:
    csv_path = tmp_path / "storage.csv"
    write_pass_csv(csv_path, N_READS, N_TAGS)
    shelfscan(None, "simulate", "aisle", "--seed", "1", "--out", str(tmp_path / "aisle"), "--no-csv")
    night_args = ["--set", f"n_aisles={NIGHT_AISLES}", "--out", str(tmp_path / "night"), "--no-csv"]
    shelfscan(None, "simulate", "warehouse", "--seed", "1", *night_args)
    return {
        "synthetic": csv_path,
        "aisle": tmp_path / "aisle" / "pass.mcap",
        "night": tmp_path / "night" / "pass.mcap",
    }


def test_storage_per_read(tmp_path):
    sources = passes(tmp_path)
    results: dict[tuple[str, str], dict] = {}
    for name, source in sources.items():
        prune = name == "synthetic"
        sqlite_url = f"sqlite:///{tmp_path / f'{name}.db'}"
        results[(name, "SQLite")] = measure(sqlite_url, sqlite_sizes, source, prune=prune)
        db = new_pg_database(PG_PREFIX)
        try:
            results[(name, "PostgreSQL")] = measure(pg_url(db), pg_sizes, source, prune=prune)
        finally:
            drop_pg_database(db)

    what = {
        "synthetic": f"synthetic CSV, {N_TAGS:,} tags read all along the pass",
        "aisle": "`simulate aisle --seed 1`",
        "night": f"`simulate warehouse --seed 1 --set n_aisles={NIGHT_AISLES}` "
        + ("(the whole night)" if NIGHT_AISLES >= WAREHOUSE_AISLES else "(a reduced night)"),
    }
    lines = [
        f"`{COMMAND}`",
        "",
        "Each pass ingested with `shelfscan ingest` into a fresh database. *Bytes per read*: the relations "
        "holding reads (`read_blocks`: table, TOAST and primary key), divided by the reads stored. *Load*: "
        "`load_reads` of the whole pass, and of every eighth of its EPCs (what a shard loads), best of three, "
        "wall / CPU seconds.",
        "",
        "| pass | reads | database | table MiB | index MiB | bytes per read | database growth per read "
        "| load whole pass (s) | load 1/8 of the EPCs (s) |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for (name, db), r in results.items():
        lines.append(
            f"| {what[name]} | {r['reads']:,} | {db} | {r['table_mib']:.1f} | {r['indexes_mib']:.2f} "
            f"| **{r['bytes_per_read']:.1f}** | {r['database_bytes_per_read']:.1f} "
            f"| {r['load_s']:.2f} / {r['load_cpu_s']:.2f} | {r['shard_s']:.3f} / {r['shard_cpu_s']:.3f} |"
        )
    lines += [
        "",
        "Retention on the synthetic pass, MiB per million reads of whole-database growth:",
        "",
        "| database | after ingest | after `shelfscan prune` | after prune + `VACUUM` |",
        "|---|---:|---:|---:|",
    ]
    for (name, db), r in results.items():
        if name == "synthetic":
            lines.append(
                f"| {db} | {r['database_mib_per_m']:.1f} | {r['after_prune']:.1f} | {r['after_vacuum']:.1f} |"
            )
    lines += [
        "",
        (
            "SQLite: `dbstat` page sizes after a WAL checkpoint. PostgreSQL 15: `pg_table_size` (TOAST included) + "
            "`pg_indexes_size`, and `pg_database_size`, after `ANALYZE`. A prune frees the space for new reads "
            "without returning it to the file system; `VACUUM` (SQLite) or `VACUUM read_blocks` (PostgreSQL) hands it "
            "back. See docs/operations.md, retention."
        ),
    ]
    replace_block("benchmarks.md", "storage", "\n".join(lines))
    print("\n".join(lines))
    for r in results.values():
        assert 5 < r["bytes_per_read"] < 500  # a read is a few dozen bytes: anything outside is a bug
