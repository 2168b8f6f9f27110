"""Peak memory of a sharded localization's steps against the pass's size, on PostgreSQL: the plan
and the finish (the steps one worker does for the whole pass) beside one shard and, for contrast,
what loading the whole pass costs (the unsharded run, and the plan before it streamed).

    .venv/bin/python tests/benchmarks/bench_shard_memory.py [--size AISLESxBAYS ...] [--set KEY=VALUE ...]
        [--seed N] [--db-url postgresql+psycopg://postgres@127.0.0.1:5432/shelfscan_bench_shard_memory]
        [--no-write]

For each size (default ``16x10`` and ``32x10``) it simulates a ``warehouse`` pass, ingests it into
a fresh database, then runs each step in a fresh interpreter under ``/usr/bin/time -v``:

- **nothing**: the imports and a connection (the interpreter's share of every figure);
- **whole pass**: load every read, build the plugin input (``build_pass_data``), as the unsharded
  run does;
- **plan**: what the ``localize`` parent job does before queueing its shards (``plan_data``:
  the pass's EPCs from the blocks' keys, the layout's summary for them, the calibration fed only
  its tags, the sweeps streamed;
  the shard list; the shared context as JSON);
- **one shard**: the largest shard's input (its tags and its aisle's reference tags), no plugin;
- **finish**: the parent's last step (error models, positions, the coverage streamed) on
  estimates written beforehand for every tag and item (each at its slot's centre plus 20 cm of
  noise: the finish's work depends on how many there are, not on how good they are).

No plugin runs, so the figures are the part of a worker's memory that grows with the data (a
plugin's working memory comes on top of the shard's). A least-squares line ``MB = fixed + B/read x
reads`` over the sizes says what grows with the pass. The table goes to the ``shard-memory`` block
of docs/benchmarks.md. Not collected by pytest.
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

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import replace_block
from bench_shards import _recreate, _shelfscan

DOC = Path(__file__).resolve().parents[2] / "docs" / "benchmarks.md"
DEFAULT_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/shelfscan_bench_shard_memory"

#: run in a fresh interpreter: one step, printing what it held as JSON
_STEP = r"""
import json, sys
import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session
import shelfscan.models  # every table, for the ORM's foreign keys
from shelfscan.db.engine import open_engine
from shelfscan.passes.models import Pass
engine = open_engine(sys.argv[1])
step = sys.argv[2]
with open(sys.argv[3]) as f:
    arg = json.load(f)
with Session(engine) as s:
    pk, pid = s.execute(select(Pass.id, Pass.pass_id)).one()
out = {"reads": 0}
if step == "whole":
    from shelfscan.localize.prepare import build_pass_data
    from shelfscan.passes.reads import load_reads
    from shelfscan.sites.export import layout_dict
    reads = load_reads(engine, pk)
    with Session(engine) as s:
        layout = layout_dict(s, epcs=set(reads["epc"].tolist()))
    data = build_pass_data(pid, reads, layout)
    out = {"reads": int(reads["t_s"].size)}
elif step == "plan":
    from shelfscan.flows.localize_shards import plan_data, plan_shards, reference_aisles
    from shelfscan.localize.shared_context import encode_context
    import time
    from shelfscan.flows import calibrate_pass
    spent = {"calibrate_s": 0.0}
    real_calibrate = calibrate_pass.calibrate
    def timed(*a, **k):
        started = time.process_time()
        try:
            return real_calibrate(*a, **k)
        finally:
            spent["calibrate_s"] += time.process_time() - started
    calibrate_pass.calibrate = timed
    data = plan_data(engine, pk, pid, None)
    reads_per_epc = data.reads_per_epc
    shards = plan_shards(data.site, reads_per_epc, 2000)
    context = {**encode_context(data.calibration, data.sweeps), "reference_aisles": reference_aisles(data.site)}
    largest = max(shards, key=lambda sh: sh.reads)
    refs = [e for e, a in context["reference_aisles"].items() if a == largest.aisle]
    out = {
        "reads": sum(reads_per_epc.values()),
        "shards": len(shards),
        "sweeps": len(data.sweeps),
        "context_kb": len(json.dumps(context)) / 1024,
        "calibration": data.calibration.source,
        "calibrate_s": spent["calibrate_s"],
        "largest": {"name": largest.name, "epcs": list(largest.epcs), "refs": refs},
        "shard_epcs": [list(sh.epcs) for sh in shards],
    }
elif step == "shard":
    from shelfscan.localize.prepare import build_pass_data
    from shelfscan.passes.reads import load_reads
    from shelfscan.sites.export import layout_dict
    with Session(engine) as s:
        layout = layout_dict(s, epcs=arg["epcs"])
    reads = load_reads(engine, pk, [*arg["epcs"], *arg["refs"]])
    data = build_pass_data(pid, reads, layout, epcs=arg["epcs"], sweeps=())
    out = {"reads": int(reads["t_s"].size)}
elif step == "estimates":  # not measured: what the shards would have written
    from shelfscan.estimates.service import replace_results
    from shelfscan.localize.api import ItemEstimate, TagEstimate
    from shelfscan.passes.reads import block_index, epc_names
    from shelfscan.sites.export import layout_dict
    rng = np.random.default_rng(0)
    for epcs in arg:
        with Session(engine) as s, s.begin():
            layout = layout_dict(s, epcs=epcs)
            centre = {sl["slot_id"]: 0.5 * (np.array(sl["min_m"]) + np.array(sl["max_m"])) for sl in layout["slots"]}
            wanted, tags, items = set(epcs), [], []
            for item in layout["items"]:
                if item.get("slot_id") not in centre:
                    continue
                at = centre[item["slot_id"]] + rng.normal(0.0, 0.2, 3)
                items.append(ItemEstimate(item["item_id"], at, np.full(3, 0.3), "fair"))
                tags += [TagEstimate(t["epc"], at + rng.normal(0.0, 0.1, 3), np.full(3, 0.3), "fair", 10)
                         for t in item["tags"] if t["epc"] in wanted]
            replace_results(s, pass_pk=pk, plugin="synthetic", plugin_version="0", params_hash="0",
                            tags=tags, items=items, only_epcs=epcs, only_items=[i.item_id for i in items])
elif step == "finish":
    from shelfscan.config import get_settings
    from shelfscan.coverage.service import store_pass_coverage
    from shelfscan.inventory.pass_error_models import fit_pass_error_models
    from shelfscan.inventory.positions import refresh_positions
    with Session(engine) as s, s.begin():
        models = fit_pass_error_models(s, pk)
        positioned = refresh_positions(s, pass_pk=pk)
        coverage = store_pass_coverage(s, pk, get_settings())
    out = {"items_positioned": positioned, "slots": coverage["slots"], "covered": coverage["slots_covered"]}
print(json.dumps(out))
"""


def _step(url: str, step: str, arg: object = None) -> tuple[dict, float, float]:
    with tempfile.NamedTemporaryFile("w", suffix=".json") as given:  # shard lists outgrow argv
        json.dump(arg, given)
        given.flush()
        done = subprocess.run(
            ["/usr/bin/time", "-v", sys.executable, "-c", _STEP, url, step, given.name],
            capture_output=True,
            text=True,
            env={**os.environ, "SHELFSCAN_DATABASE_URL": url, "SHELFSCAN_LOG_LEVEL": "WARNING"},
        )
    if done.returncode != 0:
        raise SystemExit(f"step {step} failed:\n{done.stderr[-3000:]}")
    rss_mb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", done.stderr)[1]) / 1024.0
    cpu_s = float(re.search(r"User time \(seconds\): ([\d.]+)", done.stderr)[1]) + float(
        re.search(r"System time \(seconds\): ([\d.]+)", done.stderr)[1]
    )
    return json.loads(done.stdout.strip().splitlines()[-1]), rss_mb, cpu_s


def measure_size(url: str, overrides: dict[str, object], seed: int) -> list[dict]:
    from shelfscan.sim import simulate, write_pass

    files = Path(tempfile.mkdtemp(prefix="bench-shard-memory-"))
    write_pass(simulate("warehouse", seed, **overrides), files)
    _recreate(url)
    _shelfscan(url, "layout", "import", str(files / "layout.json"))
    _shelfscan(url, "ingest", str(files / "pass.mcap"))
    for f in files.iterdir():
        f.unlink()
    files.rmdir()
    size = f"{overrides['n_aisles']}x{overrides['n_bays']}"
    rows = []
    base, rss, cpu = _step(url, "nothing")
    rows.append({"size": size, "what": "nothing (the imports and a connection)", "rss": rss, "cpu": cpu})
    whole, rss, cpu = _step(url, "whole")
    reads = whole["reads"]
    rows.append({"size": size, "what": "whole pass (the unsharded run's input)", "rss": rss, "cpu": cpu})
    plan, rss, cpu = _step(url, "plan")
    assert plan["reads"] == reads
    note = (
        f"{plan['shards']} shards, {plan['sweeps']} sweeps, context {plan['context_kb']:.0f} kB; "
        f"calibration from {plan['calibration']}: {plan['calibrate_s']:.1f} s of the CPU"
    )
    rows.append({"size": size, "what": f"plan ({note})", "rss": rss, "cpu": cpu, "step": "plan"})
    largest = plan["largest"]
    shard, rss, cpu = _step(url, "shard", {"epcs": largest["epcs"], "refs": largest["refs"]})
    rows.append(
        {
            "size": size,
            "what": f"one shard ({largest['name']}, the largest: {shard['reads']:,} reads)",
            "rss": rss,
            "cpu": cpu,
        }
    )
    _step(url, "estimates", plan["shard_epcs"])
    finished, rss, cpu = _step(url, "finish")
    note = f"{finished['items_positioned']:,} items positioned, {finished['covered']}/{finished['slots']} slots covered"
    rows.append({"size": size, "what": f"finish ({note})", "rss": rss, "cpu": cpu, "step": "finish"})
    for r in rows:
        r["reads"] = reads
        print(f"{size}: {r['what']}: {r['rss']:.0f} MB, {r['cpu']:.1f} s CPU", file=sys.stderr)
    return rows


def _fit(rows: list[dict], step: str) -> tuple[float, float] | None:
    points = [(r["reads"], r["rss"]) for r in rows if r.get("step") == step]
    if len({x for x, _ in points}) < 2:
        return None
    x, y = np.array(points, dtype=float).T
    slope, intercept = np.polyfit(x, y, 1)
    return float(intercept), float(slope) * 1024 * 1024  # MB, B/read


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", dest="sizes", action="append", default=[], metavar="AISLESxBAYS")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--db-url", default=DEFAULT_URL)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    sizes = args.sizes or ["16x10", "32x10"]
    extra: dict[str, object] = {}
    for pair in args.sets:
        key, _, value = pair.partition("=")
        extra[key] = int(value) if value.lstrip("-").isdigit() else value
    rows: list[dict] = []
    for size in sizes:
        aisles, bays = (int(v) for v in size.split("x"))
        load = os.getloadavg()[0]
        measured = measure_size(args.db_url, {"n_aisles": aisles, "n_bays": bays, **extra}, args.seed)
        for r in measured:
            r["load"] = (load + os.getloadavg()[0]) / 2
        rows.extend(measured)
    lines = [
        "| size | reads | what a process does | peak RSS (MB) | CPU (s) | load average |",
        "|---|---|---|---|---|---|",
        *(
            f"| {r['size']} | {r['reads']:,} | {r['what']} | {r['rss']:.0f} | {r['cpu']:.1f} | {r['load']:.1f} |"
            for r in rows
        ),
    ]
    fits = []
    for step in ("plan", "finish"):
        fit = _fit(rows, step)
        if fit is not None:
            mb, per_read = fit
            fits.append(
                f"{step}: {mb:.0f} MB + {per_read:.1f} B a read (least squares over the sizes), "
                f"so {mb + per_read * 1e7 / 1024 / 1024:.0f} MB at 10^7 reads"
            )
    table = "\n".join(lines) + ("\n\n" + ";\n".join(fits) + "." if fits else "")
    print(table)
    command = shlex.join(
        [
            "tests/benchmarks/bench_shard_memory.py",
            *(part for s in sizes for part in ("--size", s)),
            *(part for k, v in extra.items() for part in ("--set", f"{k}={v}")),
            "--seed",
            str(args.seed),
        ]
    )
    if not args.no_write:
        replace_block(DOC, "shard-memory", f"`.venv/bin/python {command}`\n\n{table}")


if __name__ == "__main__":
    main()
