"""Peak memory of what a worker loads to localize: a whole pass (unsharded, and the plan step of a
sharded run) against one shard (one aisle's tags and the reference tags), on PostgreSQL.

    .venv/bin/python tests/benchmarks/bench_shard_memory.py [--set KEY=VALUE ...] [--seed N]
        [--db-url postgresql+psycopg://postgres@127.0.0.1:5432/shelfscan_bench_shard_memory] [--no-write]

Simulates a ``warehouse`` pass (default ``--set n_aisles=16 --set n_bays=10``), ingests it into a
fresh database, then in a separate process under ``/usr/bin/time -v`` each time loads the reads
and the layout and builds the plugin input (``build_pass_data``) as the flows do: the whole pass,
then the largest shard the planner makes (its tags and its aisle's reference tags). No localization runs, so the figures are the part of a
worker's memory that grows with the data (the interpreter and the plugins come on top, the same
in both). The table goes to the ``shard-memory`` block of docs/benchmarks.md. Not collected by pytest.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import replace_block
from bench_shards import _recreate, _shelfscan

DOC = Path(__file__).resolve().parents[2] / "docs" / "benchmarks.md"
DEFAULT_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/shelfscan_bench_shard_memory"

#: run in a fresh interpreter: load what a worker loads, report how many reads
_LOAD = """
import json, sys
from sqlalchemy import select
from sqlalchemy.orm import Session
from shelfscan.db.engine import open_engine
from shelfscan.localize.prepare import build_pass_data
from shelfscan.passes.models import Pass
from shelfscan.passes.reads import load_reads
from shelfscan.sites.export import layout_dict
engine = open_engine(sys.argv[1])
epcs = json.loads(sys.argv[2])
if epcs == []:  # the baseline: the same imports and a connection, no data
    print(json.dumps({"reads": 0}))
    sys.exit(0)
with Session(engine) as s:
    pk, pid = s.execute(select(Pass.id, Pass.pass_id)).one()
    layout = layout_dict(s, epcs=epcs) if epcs else None
if epcs is None:
    reads = load_reads(engine, pk)
    with Session(engine) as s:
        layout = layout_dict(s, epcs=set(reads["epc"].tolist()))
else:  # the shard's tags and the reference tags of its aisle, as run_shard loads them
    reads = load_reads(engine, pk, [*epcs, *json.loads(sys.argv[3])])
# a shard takes its sweeps from the plan (a few hundred, from the parent's context)
data = build_pass_data(pid, reads, layout, epcs=epcs, **({} if epcs is None else {"sweeps": ()}))
print(json.dumps({"reads": int(reads["t_s"].size), "groups": len(data.groups)}))
"""


def _measure(url: str, epcs: list[str] | None, refs: list[str] | None = None) -> tuple[int, float, float]:
    done = subprocess.run(
        ["/usr/bin/time", "-v", sys.executable, "-c", _LOAD, url, json.dumps(epcs), json.dumps(refs or [])],
        capture_output=True,
        text=True,
        check=True,
    )
    rss_mb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", done.stderr)[1]) / 1024.0
    cpu_s = float(re.search(r"User time \(seconds\): ([\d.]+)", done.stderr)[1]) + float(
        re.search(r"System time \(seconds\): ([\d.]+)", done.stderr)[1]
    )
    return json.loads(done.stdout.strip().splitlines()[-1])["reads"], rss_mb, cpu_s


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--db-url", default=DEFAULT_URL)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    from shelfscan.flows.localize_shards import plan_shards, reference_aisles
    from shelfscan.localize.prepare import build_pass_data
    from shelfscan.sim import simulate, write_pass

    overrides: dict[str, object] = {"n_aisles": 16, "n_bays": 10}
    for pair in args.sets:
        key, _, value = pair.partition("=")
        overrides[key] = int(value) if value.lstrip("-").isdigit() else value
    files = Path(tempfile.mkdtemp(prefix="bench-shard-memory-"))
    sim = simulate("warehouse", args.seed, **overrides)
    write_pass(sim, files)
    _recreate(args.db_url)
    _shelfscan(args.db_url, "layout", "import", str(files / "layout.json"))
    _shelfscan(args.db_url, "ingest", str(files / "pass.mcap"))
    import numpy as np

    epcs, counts = np.unique(sim.reads["epc"], return_counts=True)
    whole = build_pass_data("P", sim.reads, sim.layout)
    shards = plan_shards(whole, dict(zip(epcs.tolist(), counts.tolist(), strict=True)), 2000)
    largest = max(shards, key=lambda s: s.reads)
    refs = [e for e, a in reference_aisles(whole).items() if a == largest.aisle]
    del whole
    del sim
    rows = [("nothing (the imports and a connection)", 0, *_measure(args.db_url, []))]
    rows.append(("whole pass", len(shards), *_measure(args.db_url, None)))
    rows.append(
        (f"one shard ({largest.name}, the largest)", 1, *_measure(args.db_url, list(largest.epcs), refs))
    )
    load = os.getloadavg()[0]
    lines = [
        "| what a process loads | shards | reads loaded | peak RSS (MB) | CPU (s) |",
        "|---|---|---|---|---|",
        *(f"| {name} | {n} | {reads:,} | {rss:.0f} | {cpu:.1f} |" for name, n, reads, rss, cpu in rows),
    ]
    table = "\n".join(lines) + f"\n\nLoad average {load:.1f} while measured."
    print(table)
    sets = [part for k, v in overrides.items() for part in ("--set", f"{k}={v}")]
    command = shlex.join(["tests/benchmarks/bench_shard_memory.py", *sets, "--seed", str(args.seed)])
    if not args.no_write:
        replace_block(DOC, "shard-memory", f"`.venv/bin/python {command}`\n\n{table}")


if __name__ == "__main__":
    main()
