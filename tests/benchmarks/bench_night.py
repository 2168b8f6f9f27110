"""The warehouse night end to end on PostgreSQL: ingest over HTTP, localize with ``auto`` on one
worker and on two, the nightly report, and the night's accuracy against truth.

    .venv/bin/python tests/benchmarks/bench_night.py [--size AISLESxBAYS ...] [--seed N]
        [--aisle-seeds 1-3] [--set KEY=VALUE ...] [--block NAME] [--save FILE] [--render FILE]
        [--db-url postgresql+psycopg://postgres@127.0.0.1:5432/shelfscan_night] [--no-write]

For each ``--size`` (default ``4x6``: ``--set n_aisles=4 --set n_bays=6`` of the ``warehouse``
preset; give two or three to see how each stage grows) it simulates the night's pass
(``shelfscan simulate warehouse``), then for one worker and for two:

1. recreates the database, imports the layout and creates an ``ingest,read,admin`` token
   (``shelfscan layout import``, ``shelfscan token create``);
2. **ingest**: starts ``shelfscan serve`` as its own process (no in-process worker) and uploads
   ``pass.mcap`` to ``POST /v1/passes``, which stores the reads and queues the ``auto`` localize
   job (the ``auto_localize_plugins`` setting's default);
3. **localize**: starts ``shelfscan worker`` processes (one; or one of every kind and one
   ``--kind localize_shard``, as bench_shards.py) and polls ``GET /v1/jobs/{id}`` until the job is
   done; the shards' own timings (``GET /v1/jobs?kind=localize_shard``) split it into plan, shards
   and finish;
4. on the two-worker database only: **nightly** (``shelfscan nightly --date D``, the night the
   pass belongs to), then the scoring of bench_misplacement.py (``report misplaced``, ``report
   uncertain``, ``positions``, ``tags`` against truth.json).

Every shelfscan process runs under ``/usr/bin/time -v`` (CPU = user + sys, peak RSS); the server's
ingest CPU is its process tree's CPU across the upload. Workers run single-threaded
(``OMP_NUM_THREADS=1`` and its kin). PostgreSQL's own CPU is not counted in any stage.

The night's misplaced items are set to the single aisle's density (``aisle``: 3 of 10 bays on one
face, so ``n_misplaced = 0.3 x 2 faces x aisles x bays``), so that precision and recall compare with
the ``--aisle-seeds`` single-aisle passes, which run through the same command line (SQLite, one
process, as bench_misplacement.py) to give the methods ``auto`` chose there and their accuracy.

The tables go to the ``night`` block of docs/benchmarks.md (``--block``) under the command that
made them. ``--set`` passes more simulator overrides (``--set gyro_drift_rad_s=0 --set
odometry_scale_error=0``: a robot whose reported pose does not drift). ``--save FILE`` keeps the raw
results, written after each size; ``--render FILE`` makes the tables again from them without
running anything. Wall times on a shared machine depend on its load: the load average is printed
beside them. Not collected by pytest.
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
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, date, datetime, timedelta
from pathlib import Path
from typing import Any

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import replace_block
from _seeds import parse_seeds
from bench_fetch import free_port, process_tree_cpu_s
from bench_misplacement import Pooled, headline, score_pass
from bench_shards import _recreate, _stop_worker, _time_v

DOC = Path(__file__).resolve().parents[2] / "docs" / "benchmarks.md"
DEFAULT_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/shelfscan_night"
#: misplaced items per bay and rack face in the ``aisle`` preset (3 in its 10 one-faced bays)
AISLE_MISPLACED_PER_BAY_FACE = 0.3
#: one thread per process: BLAS threads of two workers on two cores only fight (and spin)
SINGLE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def log(message: str) -> None:
    print(f"bench_night: {message}", file=sys.stderr, flush=True)


@dataclass
class Timed:
    """One stage: wall seconds, CPU seconds (user + sys) and peak RSS (MB) of each process."""

    wall_s: float
    cpu_s: float
    rss_mb: list[float] = field(default_factory=list)


def shelfscan(url: str, *args: str, timed: bool = False) -> tuple[str, Timed | None]:
    """Run the CLI to completion; with ``timed``, under ``/usr/bin/time -v``."""
    env = {**os.environ, "SHELFSCAN_DATABASE_URL": url, "SHELFSCAN_LOG_LEVEL": "WARNING", **SINGLE_THREAD}
    cmd = [sys.executable, "-m", "shelfscan.cli.main", *args]
    started = time.monotonic()
    done = subprocess.run(
        ["/usr/bin/time", "-v", *cmd] if timed else cmd, env=env, capture_output=True, text=True, check=False
    )
    wall_s = time.monotonic() - started
    if done.returncode != 0:
        raise SystemExit(f"shelfscan {shlex.join(args)} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    if not timed:
        return done.stdout, None
    cpu_s, rss_mb = _time_v(done.stderr)
    return done.stdout, Timed(wall_s, cpu_s, [rss_mb])


def start_timed(
    url: str, *args: str, extra_env: dict[str, str] | None = None, **popen: Any
) -> subprocess.Popen:
    env = {
        **os.environ,
        "SHELFSCAN_DATABASE_URL": url,
        "SHELFSCAN_LOG_LEVEL": "WARNING",
        **SINGLE_THREAD,
        **(extra_env or {}),
    }
    return subprocess.Popen(
        ["/usr/bin/time", "-v", sys.executable, "-m", "shelfscan.cli.main", *args],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
        **popen,
    )


def stop_timed(procs: list[subprocess.Popen]) -> list[tuple[float, float]]:
    """SIGTERM each (through ``/usr/bin/time``) and return its (CPU s, peak RSS MB)."""
    for p in procs:
        _stop_worker(p)
    return [_time_v(p.communicate(timeout=300)[1]) for p in procs]


def wait_until(check: Callable[[], bool], what: str, timeout_s: float, poll_s: float = 0.3) -> None:
    deadline = time.monotonic() + timeout_s
    while not check():
        if time.monotonic() > deadline:
            raise SystemExit(f"timed out waiting for {what}")
        time.sleep(poll_s)


def served(base: str, server: subprocess.Popen) -> bool:
    if server.poll() is not None:
        raise SystemExit(f"shelfscan serve exited ({server.returncode}):\n{server.stderr.read()[-3000:]}")
    try:
        return httpx.get(f"{base}/readyz", timeout=2).status_code == 200
    except httpx.HTTPError:
        return False


def parse_iso(value: str) -> datetime:
    return datetime.fromisoformat(value.replace("Z", "+00:00"))


def night_of(started_at: str, night_ends_hour_utc: int = 6) -> date:
    """The date D whose night (the 24 h before D at ``night_ends_hour_utc``, reports/nights.py)
    holds a pass started at ``started_at``."""
    t = parse_iso(started_at)
    return t.date() + timedelta(days=1) if t.hour >= night_ends_hour_utc else t.date()


def localize_timeline(
    jobs: list[dict[str, Any]], parent: dict[str, Any], started_epoch_s: float
) -> dict[str, float]:
    """Plan, shards and finish of one sharded localization from its jobs' timestamps: plan from the
    workers' start (``started_epoch_s``, this machine's clock, the database's too) to the first shard
    queued, shards until the last one finished, finish after it."""
    if not jobs:
        return {}
    queued = min(parse_iso(j["created_at"]) for j in jobs)
    last = max(parse_iso(j["finished_at"]) for j in jobs)
    return {
        "shards": len(jobs),
        "plan_wall_s": queued.timestamp() - started_epoch_s,
        "shards_wall_s": (last - queued).total_seconds(),
        "finish_wall_s": (parse_iso(parent["finished_at"]) - last).total_seconds(),
        "shards_cpu_s": sum(float((j["result"] or {}).get("cpu_s", 0.0)) for j in jobs),
        "shard_cpu_s": sorted(float((j["result"] or {}).get("cpu_s", 0.0)) for j in jobs),
    }


def two_worker_critical_path_s(one_worker: dict[str, Any]) -> tuple[float, float]:
    """The localize stage of the one-worker run, in CPU seconds, and what its critical path would be
    on two free cores: the serial part (start-up, plan, finish: the worker's CPU less its shards')
    plus the longest-processing-time schedule of the measured shard CPUs on two workers.

    On a machine shared with other work this is the figure that does not depend on the load; the
    wall time of two workers is measured beside it."""
    total_s = one_worker["localize"].cpu_s
    shards = sorted(one_worker["timeline"].get("shard_cpu_s", []), reverse=True)
    serial_s = total_s - sum(shards)
    loads = [0.0, 0.0]
    for cpu_s in shards:  # LPT: each shard to the less loaded worker, longest first
        loads[loads.index(min(loads))] += cpu_s
    return total_s, serial_s + max(loads)


def fit_line(x: list[float], y: list[float]) -> tuple[float, float]:
    """Least-squares ``y = a + b x`` over the sizes: ``a`` the fixed cost, ``b`` the cost per unit."""
    b, a = np.polyfit(np.asarray(x, float), np.asarray(y, float), 1)
    return float(a), float(b)


def one_night(url: str, files: Path, workers: int, last: bool) -> dict[str, Any]:
    """Ingest, localize on ``workers`` workers and (``last``) run the nightly report and score it."""
    load_before = os.getloadavg()[0]
    _recreate(url)
    shelfscan(url, "layout", "import", str(files / "layout.json"))
    token = json.loads(
        shelfscan(
            url,
            "token",
            "create",
            "--scope",
            "ingest",
            "--scope",
            "read",
            "--scope",
            "admin",
            "--name",
            "bench-night",
        )[0]
    )["token"]
    headers = {"Authorization": f"Bearer {token}"}
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    server = start_timed(
        url, "serve", "--no-worker", "--host", "127.0.0.1", "--port", str(port), stdout=subprocess.DEVNULL
    )
    out: dict[str, Any] = {"workers": workers}
    procs: list[subprocess.Popen] = []
    try:
        wait_until(lambda: served(base, server), "shelfscan serve", 120)
        child = int(Path(f"/proc/{server.pid}/task/{server.pid}/children").read_text().split()[0])
        cpu0, t0 = process_tree_cpu_s(child), time.monotonic()
        with (files / "pass.mcap").open("rb") as body, httpx.Client(timeout=3600) as client:
            answer = client.post(
                f"{base}/v1/passes",
                params={"filename": "pass.mcap"},
                headers={**headers, "Content-Type": "application/octet-stream"},
                content=body,
            )
        if answer.status_code != 201:
            raise SystemExit(f"upload: {answer.status_code} {answer.text[:2000]}")
        uploaded = answer.json()
        out["ingest"] = Timed(time.monotonic() - t0, process_tree_cpu_s(child) - cpu0)
        out["reads"] = int(uploaded["reads_stored"])
        (job_id,) = uploaded["job_ids"]
        pass_id = uploaded["pass_id"]
        log(f"{workers} worker(s): ingested {out['reads']:,} reads in {out['ingest'].wall_s:.1f} s")

        kinds = [[]] + [["--kind", "localize_shard"]] * (workers - 1)
        extra = {"SHELFSCAN_JOB_POLL_S": "0.2"}
        t0, t0_epoch = time.monotonic(), time.time()
        procs = [start_timed(url, "worker", *k, extra_env=extra, stdout=subprocess.DEVNULL) for k in kinds]
        job: dict[str, Any] = {}

        def done() -> bool:
            job.update(httpx.get(f"{base}/v1/jobs/{job_id}", headers=headers, timeout=30).json())
            return job["state"] in ("succeeded", "failed")

        wait_until(done, f"localize job {job_id}", 6 * 3600, poll_s=0.5)
        wall_s = time.monotonic() - t0
        measured = stop_timed(procs)
        procs = []
        if job["state"] != "succeeded":
            raise SystemExit(f"localize job {job_id} failed: {job['error']}")
        out["localize"] = Timed(wall_s, sum(c for c, _ in measured), [r for _, r in measured])
        shards = httpx.get(
            f"{base}/v1/jobs",
            params={"pass_id": pass_id, "kind": "localize_shard", "limit": 1000},
            headers=headers,
            timeout=60,
        ).json()
        out["timeline"] = localize_timeline(shards, job, t0_epoch)
        out["plugins"] = job["result"]["plugins"]
        out["tags_located"] = job["result"]["tags_located"]
        log(f"{workers} worker(s): localized in {wall_s:.1f} s, CPU {out['localize'].cpu_s:.1f} s")
        out["tags"] = sorted(
            (t["epc"], t.get("plugin"), tuple(t["position_m"]), tuple(t["sigma_m"]))
            for t in json.loads(shelfscan(url, "tags", "--format", "json")[0])
        )
        if last:
            started_at = httpx.get(f"{base}/v1/passes/{pass_id}", headers=headers, timeout=30).json()[
                "started_at"
            ]
            night = night_of(started_at)
            text, timed = shelfscan(url, "nightly", "--date", night.isoformat(), timed=True)
            out["nightly"], out["nightly_result"] = timed, json.loads(text)
            log(f"nightly {night}: {timed.wall_s:.1f} s, {out['nightly_result']['misplaced']} misplaced")
    finally:
        if procs:
            stop_timed(procs)
        server_cpu_s, server_rss_mb = stop_timed([server])[0]
    out["ingest"].rss_mb = [server_rss_mb]
    out["server_cpu_s"] = server_cpu_s
    out["load"] = (load_before + os.getloadavg()[0]) / 2
    if last:
        pooled = Pooled()
        score_pass(files, url, pooled, uncertain_cmd=True, plugin="auto")
        out["accuracy"] = headline(pooled)
        out["error_by_aisle_cm"] = error_by_aisle_cm(files, out["tags"])
    return out


def aisle_reference(seeds: list[int], work: Path) -> dict[str, Any]:
    """The same command line on single ``aisle`` passes: accuracy pooled, and the methods chosen."""
    pooled, plugins = Pooled(), {}
    for seed in seeds:
        log(f"aisle seed {seed}")
        sim = work / f"aisle-{seed}"
        db = f"sqlite:///{work / f'aisle-{seed}.db'}"
        shelfscan("sqlite://", "simulate", "aisle", "--seed", str(seed), "--out", str(sim), "--no-csv")
        shelfscan(db, "layout", "import", str(sim / "layout.json"))
        pass_id = json.loads(shelfscan(db, "ingest", str(sim / "pass.mcap"))[0])["pass_id"]
        located = json.loads(shelfscan(db, "localize", pass_id, "--plugin", "auto")[0])
        for name, run in located["plugins"].items():
            plugins[name] = plugins.get(name, 0) + int(run["tags"])
        score_pass(sim, db, pooled, uncertain_cmd=True, plugin="auto")
    return {"accuracy": headline(pooled), "plugins": plugins}


def error_by_aisle_cm(files: Path, tags: list) -> dict[str, float]:
    """Median 3D error of the located tags by the aisle their item truly stands in (the robot
    drives the aisles in the order of their ids), to show an error that grows along the night."""
    layout = json.loads((files / "layout.json").read_text())
    truth = json.loads((files / "truth.json").read_text())
    aisle_of_slot = {s["slot_id"]: s.get("aisle_id") for s in layout["slots"]}
    item_of_epc = {t["epc"]: it["item_id"] for it in layout["items"] for t in it.get("tags", [])}
    errors: dict[str, list[float]] = {}
    for epc, _, position_m, _ in tags:
        item = item_of_epc.get(epc)
        if item is None or epc not in truth["tags"] or item not in truth["items"]:
            continue
        aisle = aisle_of_slot.get(truth["items"][item]["slot_id"])
        error_m = np.linalg.norm(np.asarray(position_m) - np.asarray(truth["tags"][epc]))
        errors.setdefault(str(aisle), []).append(float(error_m))
    return {aisle: 100 * float(np.median(v)) for aisle, v in sorted(errors.items())}


def tag_methods(plugins: dict[str, Any]) -> dict[str, int]:
    return {name: int(run["tags"] if isinstance(run, dict) else run) for name, run in plugins.items()}


def methods_text(counts: dict[str, int]) -> str:
    total = sum(counts.values()) or 1
    return ", ".join(
        f"{name} {n} ({n / total:.0%})" for name, n in sorted(counts.items(), key=lambda kv: -kv[1])
    )


def us_per_read(t: Timed, reads: int) -> str:
    return f"{1e6 * t.cpu_s / reads:,.0f}"


def report(sizes: list[dict[str, Any]], aisles: dict[str, Any] | None, command: str, measured: str) -> str:
    lines = [
        f"`.venv/bin/python {command}`",
        "",
        f"Measured {measured} UTC on the 2-core machine, PostgreSQL, "
        "`auto`; CPU is user + sys of the shelfscan processes (PostgreSQL's not counted).",
        "",
        "| size | reads | stage | workers | wall (s) | CPU (s) | CPU µs per read | reads/s (wall) | peak RSS per process (MB) | load average |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in sizes:
        for r in s["runs"]:
            stages = [("ingest over HTTP", r["ingest"]), ("localize `auto`", r["localize"])]
            if "nightly" in r:
                stages.append(("nightly report", r["nightly"]))
            for name, t in stages:
                lines.append(
                    f"| {s['label']} | {r['reads']:,} | {name} | {r['workers']} | {t.wall_s:.1f} | {t.cpu_s:.1f} | "
                    f"{us_per_read(t, r['reads'])} | {r['reads'] / t.wall_s:,.0f} | "
                    f"{' / '.join(f'{m:.0f}' for m in t.rss_mb)} | {r['load']:.1f} |"
                )
    lines += [
        "",
        "| size | reads | night, 2 workers: ingest + localize + nightly, wall (s) | localize 1 -> 2 workers | "
        "plan / shards / finish wall, 2 workers (s) | shards | shards' CPU (s) | estimates, 1 worker = 2 workers | "
        "largest RSS of any process (MB) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    paths = []
    for s in sizes:
        one = next(r for r in s["runs"] if r["workers"] == 1)
        two = next(r for r in s["runs"] if r["workers"] == 2)
        night_s = two["ingest"].wall_s + two["localize"].wall_s + two["nightly"].wall_s
        tl = two["timeline"]
        rss = max(
            m for r in s["runs"] for k in ("ingest", "localize", "nightly") if k in r for m in r[k].rss_mb
        )
        lines.append(
            f"| {s['label']} | {two['reads']:,} | {night_s:.1f} | {one['localize'].wall_s / two['localize'].wall_s:.2f}x | "
            f"{tl.get('plan_wall_s', 0):.1f} / {tl.get('shards_wall_s', 0):.1f} / {tl.get('finish_wall_s', 0):.1f} | "
            f"{tl.get('shards', 0)} | {tl.get('shards_cpu_s', 0):.1f} | {'yes' if one['tags'] == two['tags'] else 'NO'} | "
            f"{rss:.0f} |"
        )
        paths.append(
            (s["label"], one["reads"], one["timeline"].get("shards", 0), *two_worker_critical_path_s(one))
        )
    lines += [
        "",
        "Localize on two free cores, from the one-worker run's CPU (serial part + the shards' CPU scheduled on two):",
        "",
        "| size | reads | shards | one worker, CPU (s) | critical path on two (s) | 1 -> 2 workers, CPU-bound |",
        "|---|---|---|---|---|---|",
        *(
            f"| {label} | {reads:,} | {n} | {t1:.1f} | {t2:.1f} | {t1 / t2:.2f}x |"
            for label, reads, n, t1, t2 in paths
        ),
    ]
    if len(sizes) >= 2:
        lines += [
            "",
            "CPU against reads over the sizes (least squares `CPU = fixed + per read x reads`), and what that gives "
            "for the full warehouse night (10^7 reads) and for 10^8 reads:",
            "",
            "| stage | fixed CPU (s) | CPU µs per read | CPU for 10^7 reads (h) | CPU for 10^8 reads (h) |",
            "|---|---|---|---|---|",
        ]
        shards_s: Callable[[dict[str, Any]], float] = lambda r: sum(r["timeline"].get("shard_cpu_s", []))
        for name, cpu_s, workers in (
            ("ingest over HTTP (server)", lambda r: r["ingest"].cpu_s, 2),
            ("localize `auto` (one worker)", lambda r: r["localize"].cpu_s, 1),
            ("... its serial part: start-up, plan, finish", lambda r: r["localize"].cpu_s - shards_s(r), 1),
            ("... its shards", shards_s, 1),
            ("nightly report", lambda r: r["nightly"].cpu_s, 2),
        ):
            runs = [next(r for r in s["runs"] if r["workers"] == workers) for s in sizes]
            a, b = fit_line([r["reads"] for r in runs], [cpu_s(r) for r in runs])
            lines.append(
                f"| {name} | {a:.1f} | {1e6 * b:,.1f} | {(a + b * 1e7) / 3600:.2f} | {(a + b * 1e8) / 3600:.1f} |"
            )
    header = "| what | " + " | ".join(f"night {s['label']}" for s in sizes)
    header += " | single aisles |" if aisles else " |"
    lines += ["", header, "|---" * (len(sizes) + 1 + bool(aisles)) + "|"]
    keys = [
        ("misplaced in truth", "misplaced_truth"),
        ("precision / recall", "precision_recall"),
        ("uncertain share of read items", "uncertain_share"),
        ("tags located", "tags_located"),
        ("per-tag 3D error median / P90 (cm)", "err_cm"),
    ]
    columns = [next(r for r in s["runs"] if "accuracy" in r)["accuracy"] for s in sizes]
    if aisles:
        columns.append(aisles["accuracy"])
    for title, key in keys:
        lines.append(f"| {title} | " + " | ".join(str(c[key]) for c in columns) + " |")
    methods = [
        methods_text(tag_methods(next(r for r in s["runs"] if r["workers"] == 2)["plugins"])) for s in sizes
    ]
    if aisles:
        methods.append(methods_text(aisles["plugins"]))
    lines.append("| tags by the method `auto` chose | " + " | ".join(methods) + " |")
    by_aisle = [next(r for r in s["runs"] if "accuracy" in r).get("error_by_aisle_cm", {}) for s in sizes]
    lines.append(
        "| per-tag 3D error median by aisle, in driving order (cm) | "
        + " | ".join(", ".join(f"{v:.0f}" for v in b.values()) for b in by_aisle)
        + (" | - |" if aisles else " |")
    )
    if aisles:
        lines += ["", f"Single aisles: `aisle` seeds {aisles['seeds']}, the same command line on SQLite."]
    return "\n".join(lines)


def _save(
    path: Path | None, results: list[dict[str, Any]], aisles: dict[str, Any] | None, measured: str | None
) -> None:
    """The raw results so far, so a long run that stops keeps the sizes it finished."""
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        saved = {"sizes": results, "aisles": aisles, "measured": measured}
        path.write_text(json.dumps(saved, default=lambda o: o.__dict__, indent=1))


def _timed(d: dict[str, Any]) -> Any:
    return Timed(**d) if set(d) == {"wall_s", "cpu_s", "rss_mb"} else d


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", dest="sizes", action="append", default=[], metavar="AISLESxBAYS")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="more simulator overrides",
    )
    parser.add_argument("--aisle-seeds", default="1-3", help="single-aisle reference passes ('' for none)")
    parser.add_argument("--db-url", default=DEFAULT_URL)
    parser.add_argument("--save", type=Path, default=None, help="also write the raw results as JSON")
    parser.add_argument(
        "--render", type=Path, default=None, metavar="JSON", help="only make the tables of an earlier --save"
    )
    parser.add_argument("--block", default="night", help="the docs/benchmarks.md block to write")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    sizes = args.sizes or ["4x6"]
    work = Path(tempfile.mkdtemp(prefix="bench-night-"))
    results: list[dict[str, Any]] = []
    aisles = None
    started = datetime.now(UTC).strftime("%Y-%m-%d %H:%M")
    measured = None
    if args.render is not None:
        saved = json.loads(args.render.read_text(), object_hook=_timed)
        results, aisles, sizes = saved["sizes"], saved["aisles"], [s["size"] for s in saved["sizes"]]
        measured = saved.get("measured")
    for size in sizes if args.render is None else []:
        if not re.fullmatch(r"\d+x\d+", size):
            raise SystemExit(f"--size {size!r}: give AISLESxBAYS, e.g. 4x6")
        n_aisles, n_bays = (int(v) for v in size.split("x"))
        n_misplaced = round(AISLE_MISPLACED_PER_BAY_FACE * 2 * n_aisles * n_bays)
        files = work / f"warehouse-{size}"
        _, sim = shelfscan(
            "sqlite://",
            "simulate",
            "warehouse",
            "--seed",
            str(args.seed),
            "--out",
            str(files),
            "--no-csv",
            "--set",
            f"n_aisles={n_aisles}",
            "--set",
            f"n_bays={n_bays}",
            "--set",
            f"n_misplaced={n_misplaced}",
            *(a for kv in args.sets for a in ("--set", kv)),
            timed=True,
        )
        log(f"{size}: simulated in {sim.wall_s:.1f} s")
        runs = [one_night(args.db_url, files, w, last=w == 2) for w in (1, 2)]
        results.append(
            {"label": f"{size} ({n_misplaced} misplaced)", "size": size, "simulate": sim, "runs": runs}
        )
        _save(args.save, results, None, None)
    if args.aisle_seeds and args.render is None:
        seeds = parse_seeds(args.aisle_seeds)
        aisles = {**aisle_reference(seeds, work), "seeds": args.aisle_seeds}
    command = "tests/benchmarks/bench_night.py " + shlex.join(
        [
            *(a for s in sizes for a in ("--size", s)),
            *(a for kv in args.sets for a in ("--set", kv)),
            "--seed",
            str(args.seed),
            "--aisle-seeds",
            args.aisle_seeds,
            *(["--db-url", args.db_url] if args.db_url != DEFAULT_URL else []),
            *(["--block", args.block] if args.block != "night" else []),
        ]
    )
    measured = measured or f"{started}-{datetime.now(UTC).strftime('%H:%M')}"
    body = report(results, aisles, command, measured)
    print(body)
    _save(args.save, results, aisles, measured)
    if not args.no_write:
        replace_block(DOC, args.block, body)


if __name__ == "__main__":
    main()
