"""Coverage against the simulator's truth: a full pass and one whose robot stops halfway.

    .venv/bin/python tests/benchmarks/bench_coverage.py [--seeds 21 22 23] [--track-end-x-m 5.0] [--no-write]

Per seed of the ``aisle`` preset (10 bays x 4 levels, 40 slots; seeds 21-23 are held out): the
pass is ingested into a fresh SQLite database and its coverage decided as the localize flow does
(``store_pass_coverage``, default settings). Truth is where the robot really went: a slot is
*passed* when its centre's x is within the x range the robot's true trajectory spanned; *beyond
reach* when its centre is farther past the robot's last x than the beam reaches sideways at the
default range (``R sin(theta)``, 1.26 m). Items: those whose tags the pass did not read, by what
coverage calls them (``missing_items``) against the truth of their assigned slot. Results go to
the ``coverage-aisle`` block of docs/service.md (``--no-write`` to skip).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def run(seed: int, track_end_x_m: float | None) -> dict:
    from shelfscan.config import Settings
    from shelfscan.coverage.service import pass_coverage, store_pass_coverage
    from shelfscan.db.engine import open_engine, session_scope
    from shelfscan.ingest.pipeline import ingest_file
    from shelfscan.inventory.queries import missing_items
    from shelfscan.passes.service import get_pass
    from shelfscan.sim import simulate, write_pass
    from shelfscan.sites.service import import_layout

    overrides = {} if track_end_x_m is None else {"track_end_x_m": track_end_x_m}
    sim = simulate("aisle", seed, **overrides)
    settings = Settings()
    with tempfile.TemporaryDirectory() as tmp:
        write_pass(sim, tmp, csv=False)
        engine = open_engine(f"sqlite:///{tmp}/bench.db")
        import_layout(engine, Path(tmp) / "layout.json")
        ingested = ingest_file(engine, Path(tmp) / "pass.mcap")
        with session_scope(engine) as session:
            pk = get_pass(session, ingested.pass_id).id
            t0 = time.process_time()
            store_pass_coverage(session, pk, settings)
            cpu_s = time.process_time() - t0
        with session_scope(engine) as session:
            records = {r["slot_id"]: r for r in pass_coverage(session, ingested.pass_id)["records"]}
            answer = missing_items(session, pass_id=ingested.pass_id)
        engine.dispose()
    x = sim.trajectory.true[:, 0]
    lo_x, hi_x = float(x.min()), float(x.max())
    reach_m = settings.coverage_range_m * np.sin(np.radians(settings.coverage_beam_half_width_deg))
    centre_x = {s["slot_id"]: 0.5 * (s["min_m"][0] + s["max_m"][0]) for s in sim.layout["slots"]}
    passed = {s for s, cx in centre_x.items() if lo_x <= cx <= hi_x}
    beyond = {s for s, cx in centre_x.items() if cx > hi_x + reach_m}
    covered = {s for s, r in records.items() if r["covered"]}
    read = set(np.unique(sim.reads["epc"]).tolist())
    item_slot = {i["item_id"]: i["slot_id"] for i in sim.layout["items"]}
    unread = {i["item_id"] for i in sim.layout["items"] if not any(t["epc"] in read for t in i["tags"])}
    called = {key: {m["item_id"] for m in answer[key]} for key in ("missing", "unread", "not_covered")}
    return {
        "seed": seed,
        "slots": len(records),
        "covered": len(covered),
        "passed": len(passed),
        "passed_covered": len(passed & covered),
        "beyond": len(beyond),
        "beyond_covered": len(beyond & covered),
        "between": len(set(records) - passed - beyond),
        "between_covered": len((set(records) - passed - beyond) & covered),
        "suspicious": sum(1 for r in records.values() if r["suspicious"]),
        "items": len(item_slot),
        "unread_items": len(unread),
        "unread_in_passed": len({i for i in unread if item_slot[i] in passed}),
        "unread_not_passed": len({i for i in unread if item_slot[i] not in passed}),
        "called_not_covered": len(called["not_covered"]),
        "not_covered_in_passed": len({i for i in called["not_covered"] if item_slot[i] in passed}),
        "called_unread": len(called["unread"]),
        "unread_called_beyond": len(
            {i for i in called["unread"] | called["missing"] if item_slot[i] in beyond}
        ),
        "called_missing": len(called["missing"]),
        "reached_x_m": hi_x,
        "cpu_s": cpu_s,
    }


def table(rows: list[dict], title: str) -> str:
    head = (
        f"**{title}**\n\n"
        "| seed | slots covered / all | passed: covered / all | partly in reach: covered / all | beyond reach: covered / all | suspicious | unread items (in passed / other slots) | called not covered (of them in passed slots) | called unread | called missing | coverage CPU s |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"| {r['seed']} | {r['covered']} / {r['slots']} ({100 * r['covered'] / r['slots']:.0f} %) "
            f"| {r['passed_covered']} / {r['passed']} | {r['between_covered']} / {r['between']} "
            f"| {r['beyond_covered']} / {r['beyond']} | {r['suspicious']} "
            f"| {r['unread_items']} ({r['unread_in_passed']} / {r['unread_not_passed']}) "
            f"| {r['called_not_covered']} ({r['not_covered_in_passed']}) | {r['called_unread']} "
            f"| {r['called_missing']} | {r['cpu_s']:.2f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[21, 22, 23])
    parser.add_argument("--track-end-x-m", type=float, default=5.0)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    full = [run(s, None) for s in args.seeds]
    short = [run(s, args.track_end_x_m) for s in args.seeds]
    load = os.getloadavg()[0]
    when = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    seeds = " ".join(str(s) for s in args.seeds)
    body = "\n\n".join(
        [
            f"Command: `.venv/bin/python tests/benchmarks/bench_coverage.py --seeds {seeds} "
            f"--track-end-x-m {args.track_end_x_m:g}` (default settings; {os.cpu_count()} cores, load "
            f"{load:.1f}, {platform.python_version()}, run {when}; CPU seconds of deciding one pass's coverage, "
            "reads already stored).",
            table(full, "Full pass (the robot drives from x = -1.5 m to 11.5 m)"),
            table(
                short,
                f"Shortened track (`--set track_end_x_m={args.track_end_x_m:g}`: the robot stops at x = {args.track_end_x_m:g} m)",
            ),
        ]
    )
    print(body)
    if not args.no_write:
        from _report import replace_block

        print(f"wrote {replace_block('service.md', 'coverage-aisle', body)}", file=sys.stderr)


if __name__ == "__main__":
    main()
