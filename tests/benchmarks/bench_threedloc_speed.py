"""Speed of the ``3dloc`` plugin on a small fixed case: reads per CPU-second, and where the time goes.

    .venv/bin/python tests/benchmarks/bench_threedloc_speed.py [--presets 3dloc-multipath,3dloc-metal-wall]
        [--seeds 1-3] [--repeat 1] [--profile] [--sort tottime|cumulative] [--top 10] [--no-write]

Simulates one one-box pass per preset and seed (``shelfscan.sim.simulate``), builds the plugin input as
the service does (``build_pass_data``) and times ``ThreeDLocLocalizer.localize`` alone. CPU time
(``time.process_time``) is the measure: on a shared host the wall time says more about the other
processes than about the plugin. With ``--profile`` the ``--top`` functions with the most own time
(``cProfile``; ``--sort cumulative``: with the most time including their callees, which shows the
stages) are listed. The table goes to the ``threedloc-speed`` block of docs/benchmarks.md;
progress on stderr. Not collected by pytest.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import shlex
import sys
import time
from pathlib import Path

from shelfscan.localize.prepare import build_pass_data
from shelfscan.sim import simulate
from shelfscan_threedloc.plugin import ThreeDLocLocalizer, ThreeDLocParams

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import replace_block
from _seeds import parse_seeds

TARGET_READS_PER_CPU_S = 20_000


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--presets", default="3dloc-multipath,3dloc-metal-wall")
    parser.add_argument("--seeds", default="1-3", help="seed range, e.g. 1-3")
    parser.add_argument("--repeat", type=int, default=1, help="runs per pass (the fastest counts)")
    parser.add_argument("--profile", action="store_true", help="list the hot functions (cProfile)")
    parser.add_argument("--sort", choices=("tottime", "cumulative"), default="tottime", help="profile order")
    parser.add_argument("--top", type=int, default=10, help="functions listed by --profile")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    command = "python tests/benchmarks/bench_threedloc_speed.py" + "".join(
        f" {shlex.quote(a)}" for a in (sys.argv[1:] if argv is None else argv)
    )
    plugin, params = ThreeDLocLocalizer(), ThreeDLocParams()
    rows, profiler = [], cProfile.Profile() if args.profile else None
    for preset in [p for p in args.presets.split(",") if p]:
        reads = boxes = 0
        cpu = wall = 0.0
        for seed in seeds:
            sim = simulate(preset, seed)
            data = build_pass_data(sim.pass_id, sim.reads, sim.layout)
            n = sum(g.n for g in data.groups)
            best_cpu, best_wall = float("inf"), float("inf")
            for _ in range(max(1, args.repeat)):
                if profiler is not None:
                    profiler.enable()
                c0, w0 = time.process_time(), time.perf_counter()
                result = plugin.localize(data, params)
                c1, w1 = time.process_time(), time.perf_counter()
                if profiler is not None:
                    profiler.disable()
                best_cpu, best_wall = min(best_cpu, c1 - c0), min(best_wall, w1 - w0)
            print(
                f"[bench_threedloc_speed] {preset} seed {seed}: {n} reads, {best_cpu:.2f} CPU-s, "
                f"{len(result.items)} boxes located",
                file=sys.stderr,
                flush=True,
            )
            reads, boxes, cpu, wall = (
                reads + n,
                boxes + len(sim.layout["items"]),
                cpu + best_cpu,
                wall + best_wall,
            )
        rows.append(
            f"| {preset} | {len(seeds)} | {boxes} | {reads} | {cpu:.2f} | {cpu / boxes:.2f} | {reads / cpu:,.0f} "
            f"| {wall:.2f} | {'met' if reads / cpu >= TARGET_READS_PER_CPU_S else 'not met'} |"
        )
    text = (
        f"Command: `.venv/bin/python {command[len('python ') :]}`\n\n"
        "| preset | passes | boxes | reads | CPU time (s) | CPU s a box | reads per CPU-second | wall time (s) "
        f"| target {TARGET_READS_PER_CPU_S:,} reads/s |\n|---|---|---|---|---|---|---|---|---|\n"
        + "\n".join(rows)
    )
    if profiler is not None:
        out = io.StringIO()
        # file names without their directories: the docs hold no path of this machine
        pstats.Stats(profiler, stream=out).strip_dirs().sort_stats(args.sort).print_stats(args.top)
        body = out.getvalue()
        text += (
            f"\n\nHot functions ({'own time' if args.sort == 'tottime' else 'time with callees'}, cProfile):\n\n```\n"
            + body[body.index("ncalls") :].rstrip()
            + "\n```"
        )
    print(text)
    if not args.no_write:
        replace_block("benchmarks.md", "threedloc-speed", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
