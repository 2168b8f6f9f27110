"""Simulator speed: generation and file writing, per preset, into docs/benchmarks.md (block ``simulator``).

Run:  .venv/bin/python tests/benchmarks/bench_simulator.py            # aisle + warehouse, with files
      .venv/bin/python tests/benchmarks/bench_simulator.py --presets aisle 3dloc-multipath --no-write

Generation (``shelfscan.sim.simulate``) and writing (``write_pass``: CSV, then MCAP) are timed
separately, as wall-clock and as process CPU time (the machine is shared; CPU time is what one
unloaded core would need).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import replace_block  # noqa: E402
from shelfscan.sim import simulate  # noqa: E402
from shelfscan.sim.writer import write_csv, write_json, write_mcap  # noqa: E402


def _timed(fn, *args, **kw):  # type: ignore[no-untyped-def]
    wall, cpu = time.perf_counter(), time.process_time()
    value = fn(*args, **kw)
    return value, time.perf_counter() - wall, time.process_time() - cpu


def _write_json_files(sim, out: Path) -> None:  # type: ignore[no-untyped-def]
    write_json(sim.layout, out / "layout.json")
    write_json(sim.truth, out / "truth.json")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["aisle", "warehouse"])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-write", action="store_true", help="time generation only")
    parser.add_argument("--no-report", action="store_true", help="print, do not touch docs/benchmarks.md")
    args = parser.parse_args()

    rows = []
    for preset in args.presets:
        print(f"{preset}: generating ...", file=sys.stderr, flush=True)
        sim, gen_wall, gen_cpu = _timed(simulate, preset, args.seed)
        row = {
            "preset": preset,
            "reads": sim.n_reads,
            "tags": len(sim.truth["tags"]),
            "items": len(sim.layout["items"]),
            "gen_wall": gen_wall,
            "gen_cpu": gen_cpu,
        }
        print(f"{preset}: {sim.n_reads} reads in {gen_wall:.1f} s wall, {gen_cpu:.1f} s CPU", file=sys.stderr)
        if not args.no_write:
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp)
                _, json_wall, _ = _timed(_write_json_files, sim, out)
                _, csv_wall, csv_cpu = _timed(write_csv, sim, out / "pass.csv")
                print(f"{preset}: pass.csv in {csv_wall:.1f} s", file=sys.stderr, flush=True)
                _, mcap_wall, mcap_cpu = _timed(write_mcap, sim, out / "pass.mcap")
                print(f"{preset}: pass.mcap in {mcap_wall:.1f} s", file=sys.stderr, flush=True)
                row.update(
                    json_wall=json_wall,
                    csv_wall=csv_wall,
                    csv_cpu=csv_cpu,
                    mcap_wall=mcap_wall,
                    mcap_cpu=mcap_cpu,
                    csv_mb=(out / "pass.csv").stat().st_size / 1e6,
                    mcap_mb=(out / "pass.mcap").stat().st_size / 1e6,
                )
        rows.append(row)
        del sim

    def cell(row: dict, key: str, fmt: str) -> str:
        return format(row[key], fmt) if key in row else "-"

    lines = [
        "Command: `.venv/bin/python tests/benchmarks/bench_simulator.py "
        f"--presets {' '.join(args.presets)}"
        f"{' --no-write' if args.no_write else ''}` (seed {args.seed}; {platform.python_implementation()} "
        f"{platform.python_version()}, {os.cpu_count()} cores, "
        f"run {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}).",
        "Wall-clock and CPU seconds; the machine was shared with other work, "
        "so wall time can exceed CPU time.",
        "",
        "| preset | reads | tags | items | generate wall s | generate CPU s | reads/s (CPU) "
        "| pass.csv s (CPU) | pass.mcap s (CPU) | csv MB | mcap MB |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['preset']} | {r['reads']:,} | {r['tags']:,} | {r['items']:,} | {r['gen_wall']:.1f} | "
            f"{r['gen_cpu']:.1f} | {r['reads'] / max(r['gen_cpu'], 1e-9):,.0f} | "
            f"{cell(r, 'csv_wall', '.1f')} ({cell(r, 'csv_cpu', '.1f')}) | "
            f"{cell(r, 'mcap_wall', '.1f')} ({cell(r, 'mcap_cpu', '.1f')}) | {cell(r, 'csv_mb', '.0f')} | "
            f"{cell(r, 'mcap_mb', '.0f')} |"
        )
    body = "\n".join(lines)
    print(body)
    if not args.no_report:
        print(f"wrote {replace_block('benchmarks.md', 'simulator', body)}", file=sys.stderr)


if __name__ == "__main__":
    main()
