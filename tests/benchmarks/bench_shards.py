"""Sharded localization on PostgreSQL: one worker against two, and a worker's peak memory with and
without shards.

    .venv/bin/python tests/benchmarks/bench_shards.py [--set KEY=VALUE ...] [--seed N] [--plugin NAME]
        [--db-url postgresql+psycopg://postgres@127.0.0.1:5432/shelfscan_bench_shards] [--runs unsharded,1,2]
        [--no-write]

Simulates a reduced ``warehouse`` pass (default ``--set n_aisles=4 --set n_bays=6``), then for
each run recreates the database, imports the layout, ingests the pass, queues one localize job and
starts ``shelfscan worker`` processes under ``/usr/bin/time -v`` until the job has finished:

- ``unsharded``: one worker, ``SHELFSCAN_LOCALIZE_SHARD_TAGS=0`` (the pass as one job, as before);
- ``1``: one worker, sharded;
- ``2``: two workers, sharded: one of every kind (it plans and finishes the pass, and takes shards)
  and one ``--kind localize_shard`` (it only ever holds one shard's reads).

Each worker runs single-threaded (``OMP_NUM_THREADS=1`` and its kin), as a deployment with one
worker per core should. It reports each run's wall time (job created to job finished), the workers' CPU (user + sys, from
``/usr/bin/time``), their peak RSS, and whether the estimates equal the unsharded run's. The table
goes to the ``shards`` block of docs/benchmarks.md under the command that made it. Wall times on a
shared machine depend on its load: the load average is printed beside them. Not collected by pytest.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import replace_block
from shelfscan.db.engine import open_engine, session_scope
from shelfscan.estimates.models import TagEstimate
from shelfscan.jobs import runs
from shelfscan.jobs.models import Job
from shelfscan.passes.models import Pass
from shelfscan.sim import simulate, write_pass
from sqlalchemy import create_engine, func, select, text
from sqlalchemy.engine import make_url

DOC = Path(__file__).resolve().parents[2] / "docs" / "benchmarks.md"
DEFAULT_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/shelfscan_bench_shards"


def _recreate(url: str) -> None:
    name = make_url(url).database
    admin = create_engine(make_url(url).set(database="postgres"), isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        c.execute(text(f'CREATE DATABASE "{name}"'))
    admin.dispose()


def _shelfscan(url: str, *args: str, env: dict[str, str] | None = None) -> None:
    subprocess.run(
        [sys.executable, "-m", "shelfscan.cli.main", *args],
        env={**os.environ, "SHELFSCAN_DATABASE_URL": url, **(env or {})},
        check=True,
        stdout=subprocess.DEVNULL,
    )


def _time_v(stderr: str) -> tuple[float, float]:
    """(user + sys CPU seconds, peak RSS in MB) from ``/usr/bin/time -v``'s report."""
    user = float(re.search(r"User time \(seconds\): ([\d.]+)", stderr)[1])
    system = float(re.search(r"System time \(seconds\): ([\d.]+)", stderr)[1])
    rss_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", stderr)[1])
    return user + system, rss_kb / 1024.0


def _estimates(url: str) -> list[tuple]:
    engine = open_engine(url)
    with session_scope(engine) as session:
        rows = sorted(
            (r.plugin, r.epc, r.x_m, r.y_m, r.z_m, r.sigma_x_m, r.quality, r.reads_used)
            for r in session.scalars(select(TagEstimate))
        )
    engine.dispose()
    return rows


def _stop_worker(timed: subprocess.Popen) -> None:
    """SIGTERM to the worker under ``/usr/bin/time`` (time itself does not pass signals on); it
    finishes the job in hand and exits, and time then writes its report."""
    children = Path(f"/proc/{timed.pid}/task/{timed.pid}/children")
    pids = children.read_text().split() if children.exists() else []
    for pid in pids:
        os.kill(int(pid), signal.SIGTERM)
    if not pids:
        timed.terminate()


def run(url: str, files: Path, plugin: str, workers: int, sharded: bool) -> dict:
    _recreate(url)
    _shelfscan(url, "layout", "import", str(files / "layout.json"))
    _shelfscan(url, "ingest", str(files / "pass.mcap"))
    engine = open_engine(url)
    with session_scope(engine) as session:
        pass_id = session.scalar(select(Pass.pass_id))
        reads = session.scalar(select(func.sum(Pass.reads_stored)))
        job_id = runs.start_localization(session, pass_id, plugin, {})["job_id"]
    env = {
        **os.environ,
        "SHELFSCAN_DATABASE_URL": url,
        "SHELFSCAN_JOB_POLL_S": "0.2",
        "SHELFSCAN_LOCALIZE_SHARD_TAGS": "2000" if sharded else "0",
        "SHELFSCAN_LOG_LEVEL": "WARNING",
        # one thread per worker: BLAS threads of two workers on two cores only fight (and spin)
        "OMP_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
    }
    kinds = [[]] + [["--kind", "localize_shard"]] * (workers - 1)
    started = time.monotonic()
    procs = [
        subprocess.Popen(
            ["/usr/bin/time", "-v", sys.executable, "-m", "shelfscan.cli.main", "worker", *k],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for k in kinds
    ]
    try:
        while True:
            with session_scope(engine) as session:
                job = session.get(Job, job_id)
                if job.state in ("succeeded", "failed"):
                    break
            time.sleep(0.2)
        wall_s = time.monotonic() - started
        with session_scope(engine) as session:
            job = session.get(Job, job_id)
            state, error, result = job.state, job.error, job.result
            shards = session.scalar(select(func.count()).where(Job.parent_pk == job_id))
    finally:
        for p in procs:
            _stop_worker(p)
        outputs = [p.communicate(timeout=300)[1] for p in procs]
    engine.dispose()
    if state != "succeeded":
        raise SystemExit(f"job {job_id} {state}: {error}")
    measured = [_time_v(o) for o in outputs]
    return {
        "workers": workers,
        "sharded": sharded,
        "shards": shards,
        "reads": int(reads),
        "wall_s": wall_s,
        "cpu_s": sum(c for c, _ in measured),
        "rss_mb": [r for _, r in measured],
        "tags_located": result["tags_located"],
        "estimates": _estimates(url),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--plugin", default="auto")
    parser.add_argument("--db-url", default=DEFAULT_URL)
    parser.add_argument("--runs", default="unsharded,1,2")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    overrides = {"n_aisles": 4, "n_bays": 6}
    for pair in args.sets:
        key, _, value = pair.partition("=")
        overrides[key] = int(value) if value.lstrip("-").isdigit() else value
    files = Path(tempfile.mkdtemp(prefix="bench-shards-"))
    write_pass(simulate("warehouse", args.seed, **overrides), files)
    results = []
    for name in args.runs.split(","):
        sharded = name != "unsharded"
        workers = 1 if name == "unsharded" else int(name)
        load = os.getloadavg()[0]
        r = run(args.db_url, files, args.plugin, workers, sharded)
        r["load"] = (load + os.getloadavg()[0]) / 2
        results.append(r)
        print(
            f"{name}: {r['shards']} shards, wall {r['wall_s']:.1f} s, CPU {r['cpu_s']:.1f} s, "
            f"peak RSS {', '.join(f'{m:.0f}' for m in r['rss_mb'])} MB, load {r['load']:.1f}",
            file=sys.stderr,
        )
    reference = results[0]["estimates"]
    sets = " ".join(f"--set {k}={v}" for k, v in overrides.items())
    lines = [
        "| run | workers | shards | reads | wall (s) | CPU, all workers (s) | reads/s (wall) | peak RSS per worker (MB) | load average | estimates = first run's |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    base_wall = next((r["wall_s"] for r in results if r["sharded"] and r["workers"] == 1), None)
    for r in results:
        name = "unsharded" if not r["sharded"] else f"sharded, {r['workers']} worker(s)"
        lines.append(
            f"| {name} | {r['workers']} | {r['shards']} | {r['reads']:,} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | "
            f"{r['reads'] / r['wall_s']:,.0f} | {' / '.join(f'{m:.0f}' for m in r['rss_mb'])} | {r['load']:.1f} | "
            f"{'yes' if r['estimates'] == reference else 'NO'} |"
        )
    if base_wall is not None:
        for r in results:
            if r["sharded"] and r["workers"] > 1:
                lines.append("")
                lines.append(
                    f"1 -> {r['workers']} workers: {base_wall / r['wall_s']:.2f}x (wall, under load)."
                )
    table = "\n".join(lines)
    print(table)
    command = "tests/benchmarks/bench_shards.py " + shlex.join(
        [
            *(["--plugin", args.plugin] if args.plugin != "auto" else []),
            *sets.split(),
            "--seed",
            str(args.seed),
        ]
    )
    if not args.no_write:
        replace_block(DOC, "shards", f"`.venv/bin/python {command}`\n\n{table}")


if __name__ == "__main__":
    main()
