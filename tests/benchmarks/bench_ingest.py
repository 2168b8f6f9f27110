"""Ingestion speed: a 10^6-read pass as MCAP and as CSV, into SQLite and into PostgreSQL.

    .venv/bin/python tests/benchmarks/bench_ingest.py [--reads 1000000] [--pg-url URL] [--workdir DIR]
        [--epcs impinj|sgtin] [--inputs MCAP,CSV] [--databases sqlite,postgresql]

Each ingest runs ``shelfscan.ingest.pipeline.ingest_file`` in a fresh child process on a fresh,
migrated database; the child reports the time of the ingest call alone and its peak RSS
(``resource.getrusage`` maxrss, so imports count too). The ceiling is PostgreSQL's own
``psql \\copy`` of the very block rows ingestion stored, exported to CSV, into the same empty table.
Results go to the ``ingest`` block of docs/benchmarks.md (``--no-write`` to skip).

``--epcs sgtin`` gives the 2,000 tags SGTIN-96 EPCs instead of chip-style ``E280...`` ones, so every
new EPC is decoded as a GS1 identity at ingest (the costlier case; docs/gs1.md).
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

T0 = 1_765_584_000.0
READS_PER_S = 1000.0
TF_HZ = 20.0
SPEED_M_S = 0.3
N_TAGS = 2000
PORTS = (1, 2, 3, 4)
TARGET_READS_S = {"postgresql": 150_000, "sqlite": 100_000}
#: How the rows parse: the default (a child process for big files) and in-process parsing.
PARSING = {"auto": "child process", "never": "in-process"}
PEAK_RSS_LIMIT_MB = 500
PG_ADMIN_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"


def _reads(n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(20261213)
    t = T0 + np.sort(rng.uniform(0.0, n / READS_PER_S, n))
    return {
        "t_s": t,
        "epc_i": rng.integers(0, N_TAGS, n),
        "port": rng.choice(PORTS, n),
        "phase": rng.uniform(0.0, 2 * math.pi, n),
        "rssi": rng.uniform(-80.0, -40.0, n),
        "channel": rng.integers(1, 51, n),
    }


#: Which EPCs the tags carry (``--epcs``): chip-style ones no GS1 scheme decodes, or SGTIN-96.
EPC_KIND = "impinj"


def _epc(i: int) -> str:
    if EPC_KIND == "sgtin":
        # SGTIN-96, filter 1, partition 5 (company prefix 0614141, item reference 812345), serial i
        return f"3034257BF7194E{0x4000000000 + i:010X}"
    return f"E2801160600002091234{i:04X}"


def _antenna_in_base(port: int) -> tuple[float, float, float]:
    return (0.1, 0.25, 0.3 + 0.4 * port)


def make_mcap(path: Path, n: int) -> None:
    """A realistic pass: reads interleaved with /tf at 20 Hz, four antennas on /tf_static."""
    from shelfscan.formats.mcap_pass import PassMcapWriter, Transform

    r = _reads(n)
    duration_s = n / READS_PER_S
    tf_times = T0 - 0.5 + np.arange(int((duration_s + 1.0) * TF_HZ) + 1) / TF_HZ
    with PassMcapWriter(path) as w:
        w.add_pass_metadata(pass_id="BENCH-MCAP", robot_id="bench")
        w.add_transforms(
            [
                Transform(
                    T0, "base_link", f"rfid_ant_{p}", _antenna_in_base(p), (0.0, 0.0, -0.7071068, 0.7071068)
                )
                for p in PORTS
            ],
            static=True,
        )
        k = 0
        for i in range(n):
            while k < len(tf_times) and tf_times[k] <= r["t_s"][i]:
                w.add_transforms(
                    [
                        Transform(
                            float(tf_times[k]), "map", "base_link", (SPEED_M_S * (tf_times[k] - T0), 0.0, 0.0)
                        )
                    ]
                )
                k += 1
            ch = int(r["channel"][i])
            w.add_read(
                t_s=float(r["t_s"][i]),
                epc=_epc(int(r["epc_i"][i])),
                antenna_port=int(r["port"][i]),
                phase_rad=float(r["phase"][i]),
                rssi_dbm=float(r["rssi"][i]),
                frequency_hz=902_750_000.0 + 500_000.0 * (ch - 1),
                channel_index=ch,
            )
        for t in tf_times[k:]:
            w.add_transforms([Transform(float(t), "map", "base_link", (SPEED_M_S * (t - T0), 0.0, 0.0))])


def make_csv(path: Path, n: int) -> None:
    r = _reads(n)
    x = SPEED_M_S * (r["t_s"] - T0) + 0.1
    with open(path, "w") as fh:
        fh.write(
            "timestamp_s,epc,antenna_port,phase_rad,rssi_dbm,frequency_hz,antenna_x_m,antenna_y_m,antenna_z_m,channel_index\n"
        )
        epcs = [_epc(i) for i in range(N_TAGS)]
        for i in range(n):
            p = int(r["port"][i])
            ch = int(r["channel"][i])
            fh.write(
                f"{r['t_s'][i]:.6f},{epcs[r['epc_i'][i]]},{p},{r['phase'][i]:.5f},{r['rssi'][i]:.2f},"
                f"{902_750_000 + 500_000 * (ch - 1)},{x[i]:.4f},0.2500,{0.3 + 0.4 * p:.4f},{ch}\n"
            )


def child(url: str, file: str) -> None:
    """Runs in a fresh process: one ingest, then its numbers as JSON on stdout.

    With ``url`` ``parse-only``, the file is only read, checked and placed (no database), which
    splits the ingest time into parsing and storing.
    """
    path = Path(file)
    started = time.perf_counter()
    if url == "parse-only":
        from shelfscan.config import get_settings
        from shelfscan.ingest import csv as csv_source
        from shelfscan.ingest import mcap as mcap_source

        chunk = get_settings().ingest_chunk_reads
        if path.suffix == ".mcap":
            batches = mcap_source.iter_batches(
                path, path.name, mcap_source.read_transforms(path, path.name), chunk
            )
        else:
            batches = csv_source.iter_batches(path, path.name, chunk)
        stored, rejected = 0, 0
        for batch in batches:
            stored += len(batch)
            rejected += sum(batch.rejected.values())
    else:
        from shelfscan.db.engine import open_engine
        from shelfscan.ingest.pipeline import ingest_file
        from shelfscan.observability.progress import board

        engine = open_engine(url)
        started = time.perf_counter()
        result = ingest_file(engine, path, progress=board())
        stored, rejected = result.reads_stored, result.reads_rejected
    elapsed = time.perf_counter() - started
    # the parser process, when used, is a child of this one and holds its own chunks
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    maxrss_mb = (own.ru_maxrss + children.ru_maxrss) / 1024
    # CPU seconds of the whole process (imports included) and its parser: on a shared machine a
    # change shows here when wall time is drowned by other work
    cpu_s = own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime
    print(
        json.dumps(
            {
                "elapsed_s": elapsed,
                "reads_stored": stored,
                "reads_rejected": rejected,
                "maxrss_mb": maxrss_mb,
                "cpu_s": cpu_s,
            }
        )
    )


def _parsing_label(parsing: str, path: Path) -> str:
    from shelfscan.config import get_settings
    from shelfscan.ingest.parse_process import wanted

    if parsing == "auto" and not wanted(
        "auto", path.stat().st_size, get_settings().ingest_parse_process_min_bytes
    ):
        return "in-process (auto: small file or one core)"
    return PARSING[parsing]


def _run_child(url: str, file: Path, parsing: str = "auto") -> dict:
    env = {**os.environ, "SHELFSCAN_INGEST_PARSE_PROCESS": parsing}
    proc = subprocess.run(
        [sys.executable, __file__, "--child", url, str(file)],
        capture_output=True,
        text=True,
        check=False,
        env=env,
    )
    if proc.returncode != 0:
        raise SystemExit(f"ingest of {file} into {url} failed:\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _pg_database(admin_url: str) -> tuple[str, str]:
    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    name = f"shelfscan_bench_{uuid.uuid4().hex[:8]}"
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    admin.dispose()
    return name, make_url(admin_url).set(database=name).render_as_string(hide_password=False)


def _drop_pg(admin_url: str, name: str) -> None:
    from sqlalchemy import create_engine, text

    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    admin.dispose()


def _migrate(url: str) -> None:
    from shelfscan.db.engine import open_engine

    open_engine(url).dispose()


def _psql_ceiling(url: str, workdir: Path) -> dict:
    """``psql \\copy`` of the block rows ingestion stored, from CSV, into the emptied table."""
    from sqlalchemy.engine import make_url

    u = make_url(url)
    psql = [
        "psql",
        "-X",
        "-q",
        "-h",
        u.host or "127.0.0.1",
        "-p",
        str(u.port or 5432),
        "-U",
        u.username or "postgres",
        u.database,
    ]
    rows_csv = workdir / "ceiling_rows.csv"
    columns = "pass_pk, epc_pk, first_seq, n_reads, readers, data"
    subprocess.run(
        [*psql, "-c", f"\\copy (SELECT {columns} FROM read_blocks) TO '{rows_csv}' CSV"], check=True
    )
    subprocess.run([*psql, "-c", "TRUNCATE read_blocks", "-c", "CHECKPOINT"], check=True)
    started = time.perf_counter()
    subprocess.run([*psql, "-c", f"\\copy read_blocks ({columns}) FROM '{rows_csv}' CSV"], check=True)
    elapsed = time.perf_counter() - started
    with open(rows_csv) as f:
        blocks = list(csv.reader(f))
    rows_csv.unlink()
    # "rows" counts reads, so the ceiling compares with ingestion's reads/s
    return {"elapsed_s": elapsed, "rows": sum(int(b[3]) for b in blocks), "blocks": len(blocks)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reads", type=int, default=1_000_000)
    parser.add_argument("--pg-url", default=os.environ.get("SHELFSCAN_TEST_PG_URL", PG_ADMIN_URL))
    parser.add_argument(
        "--workdir", type=Path, default=Path(tempfile.gettempdir()) / "shelfscan-bench-ingest"
    )
    parser.add_argument(
        "--no-write", action="store_true", help="print the table, do not update docs/benchmarks.md"
    )
    parser.add_argument(
        "--epcs", choices=("impinj", "sgtin"), default="impinj", help="the tags' EPCs (see above)"
    )
    parser.add_argument("--inputs", default="MCAP,CSV", help="comma-separated subset of MCAP,CSV")
    parser.add_argument(
        "--databases", default="sqlite,postgresql", help="comma-separated subset of sqlite,postgresql"
    )
    parser.add_argument("--child", nargs=2, metavar=("URL", "FILE"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(*args.child)
        return

    global EPC_KIND
    EPC_KIND = args.epcs
    args.workdir.mkdir(parents=True, exist_ok=True)
    stem = f"pass-{args.reads}" + ("" if args.epcs == "impinj" else f"-{args.epcs}")
    mcap_path = args.workdir / f"{stem}.mcap"
    csv_path = args.workdir / f"{stem}.csv"
    inputs = {"MCAP": mcap_path, "CSV": csv_path}
    inputs = {fmt: inputs[fmt] for fmt in args.inputs.split(",")}
    databases = args.databases.split(",")
    for path, make in ((mcap_path, make_mcap), (csv_path, make_csv)):
        if path in inputs.values() and not path.exists():
            print(f"writing {path} ...", file=sys.stderr)
            make(path.with_suffix(".tmp" + path.suffix), args.reads)
            path.with_suffix(".tmp" + path.suffix).rename(path)

    load_before = os.getloadavg()
    rows = []
    ceiling = None
    parse_s = {}
    for fmt, path in inputs.items():
        parse_s[fmt] = _run_child("parse-only", path)["elapsed_s"]
        print(f"{fmt}: parsing alone {parse_s[fmt]:.1f} s", file=sys.stderr)
        for backend, parsing in itertools.product(databases, PARSING):
            if backend == "sqlite":
                db = args.workdir / "bench.db"
                for suffix in ("", "-wal", "-shm"):
                    Path(f"{db}{suffix}").unlink(missing_ok=True)
                url, name = f"sqlite:///{db}", None
            else:
                name, url = _pg_database(args.pg_url)
            try:
                _migrate(url)
                result = _run_child(url, path, parsing)
                if backend == "postgresql" and fmt == "MCAP" and ceiling is None:
                    ceiling = _psql_ceiling(url, args.workdir)
                    print(f"psql \\copy ceiling: {ceiling['elapsed_s']:.1f} s", file=sys.stderr)
            finally:
                if name:
                    _drop_pg(args.pg_url, name)
            rate = result["reads_stored"] / result["elapsed_s"]
            label = _parsing_label(parsing, path)
            rows.append((fmt, backend, label, result, rate))
            print(
                f"{fmt} -> {backend} ({label}): {result['reads_stored']:,} reads in {result['elapsed_s']:.1f} s = {rate:,.0f} reads/s, "
                f"{result['cpu_s']:.1f} CPU s, peak RSS {result['maxrss_mb']:.0f} MB",
                file=sys.stderr,
            )
    load_after = os.getloadavg()

    command = (
        "`.venv/bin/python tests/benchmarks/bench_ingest.py"
        + ("" if args.reads == 1_000_000 else f" --reads {args.reads}")
        + ("" if args.epcs == "impinj" else f" --epcs {args.epcs}")
        + ("" if args.inputs == "MCAP,CSV" else f" --inputs {args.inputs}")
        + ("" if args.databases == "sqlite,postgresql" else f" --databases {args.databases}")
        + "`"
    )
    lines = [
        command,
        "",
        f"{args.reads:,}-read pass, one ingest per row in a fresh process on a fresh database "
        f"(load average {load_before[0]:.1f} before, {load_after[0]:.1f} after, on 2 cores).",
        "",
        "| input | database | parsing | reads stored | rejected | ingest s | parsing alone s | reads/s | target reads/s | peak RSS MB |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for fmt, backend, parsing, result, rate in rows:
        target = TARGET_READS_S[backend]
        mark = "met" if rate >= target else "**missed**"
        lines.append(
            f"| {fmt} | {backend} | {parsing} | {result['reads_stored']:,} | {result['reads_rejected']:,} | {result['elapsed_s']:.1f} | "
            f"{parse_s[fmt]:.1f} | {rate:,.0f} | {target:,} ({mark}) | {result['maxrss_mb']:.0f} |"
        )
    if ceiling:
        ceiling_rate = ceiling["rows"] / ceiling["elapsed_s"]
        pg = {
            fmt: rate
            for fmt, backend, parsing, _, rate in rows
            if backend == "postgresql" and parsing == PARSING["auto"]
        }
        lines += [
            "",
            f"Ceiling: `psql \\copy` of the same {ceiling['rows']:,} reads ({ceiling['blocks']:,} block rows) from CSV "
            f"into the emptied `read_blocks` took {ceiling['elapsed_s']:.1f} s = {ceiling_rate:,.0f} reads/s; "
            "ingestion reaches "
            + ", ".join(f"{fmt} {rate / ceiling_rate:.0%}" for fmt, rate in pg.items())
            + " of it.",
        ]
    lines += [
        "",
        '"Parsing alone" reads, checks and places the same file without a database, so the rest of an ingest is '
        "storing. By default (`ingest_parse_process = auto`, files of 16 MiB and more) a child process parses while "
        "the ingest stores, so the two overlap on two cores; `in-process` rows (`SHELFSCAN_INGEST_PARSE_PROCESS=never`) "
        "parse on the ingest's own thread, where a writer thread overlaps only the database's own work. Peak RSS adds "
        "the parser's. "
        "In a cProfile run of MCAP parsing, JSON decoding (`orjson.loads` on a chunk's messages joined into one array) "
        "is about a third of the time and zstd decompression (each chunk twice: the transforms pass, then the reads "
        "pass) the next largest item; per-field list comprehensions and checks make up the rest.",
    ]
    body = "\n".join(lines)
    print(body)
    # the docs' table is the whole matrix on the default tags; a subset or other tags only print
    if not args.no_write and command == "`.venv/bin/python tests/benchmarks/bench_ingest.py`":
        from _report import replace_block

        print(f"wrote {replace_block('benchmarks.md', 'ingest', body)}", file=sys.stderr)


if __name__ == "__main__":
    main()
