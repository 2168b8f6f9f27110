"""Simulator speed: generation and file writing, per preset, into docs/benchmarks.md (block ``simulator``).

Run:  .venv/bin/python tests/benchmarks/bench_simulator.py            # aisle + warehouse, with files
      .venv/bin/python tests/benchmarks/bench_simulator.py --presets warehouse --no-csv --baseline
      .venv/bin/python tests/benchmarks/bench_simulator.py --presets warehouse --set n_aisles=10 --no-report

Generation (``shelfscan.sim.simulate``, its chunks of rounds in ``--workers`` processes) and
writing (``write_csv``, then ``write_mcap``) are timed separately, as wall-clock and as CPU time of
this process and its worker processes together (the machine is shared; CPU time is what unloaded
cores would need). ``--baseline`` also times the former pass.mcap writer (one message at a time
through ``mcap.writer.Writer``) on the same pass and checks that both files are the same bytes.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[2]))  # for tests.sim.mcap_reference

from _report import replace_block  # noqa: E402
from shelfscan.ingest.parse_process import usable_cores  # noqa: E402
from shelfscan.observability.progress import board  # noqa: E402
from shelfscan.sim import simulate  # noqa: E402
from shelfscan.sim.config import parse_override  # noqa: E402
from shelfscan.sim.writer import write_csv, write_json, write_mcap  # noqa: E402

from tests.sim.mcap_reference import mcap_library_writer, write_mcap_one_by_one  # noqa: E402


def _cpu_s() -> float:
    """CPU seconds of this process and of its children that have ended (the pool's workers)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _timed(fn, *args, **kw):  # type: ignore[no-untyped-def]
    wall, cpu = time.perf_counter(), _cpu_s()
    value = fn(*args, **kw)
    return value, time.perf_counter() - wall, _cpu_s() - cpu


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(1 << 24):
            digest.update(block)
    return digest.hexdigest()


def _former_mcap(sim, path: Path) -> Path:  # type: ignore[no-untyped-def]
    with mcap_library_writer():
        return write_mcap_one_by_one(sim, path)


def _write_json_files(sim, out: Path) -> None:  # type: ignore[no-untyped-def]
    write_json(sim.layout, out / "layout.json")
    write_json(sim.truth, out / "truth.json")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["aisle", "warehouse"])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument(
        "--workers", type=int, default=usable_cores(), help="processes generating (default: cores)"
    )
    parser.add_argument("--no-write", action="store_true", help="time generation only")
    parser.add_argument("--no-csv", action="store_true", help="write pass.mcap only")
    parser.add_argument("--baseline", action="store_true", help="also time the former pass.mcap writer")
    parser.add_argument("--no-report", action="store_true", help="print, do not touch docs/benchmarks.md")
    args = parser.parse_args()
    settings = dict(parse_override(text) for text in args.overrides)

    rows = []
    for preset in args.presets:
        print(f"{preset}: generating ...", file=sys.stderr, flush=True)
        with board().task(f"simulate {preset}", unit="chunks of inventory rounds") as task:
            sim, gen_wall, gen_cpu = _timed(
                simulate, preset, args.seed, progress=task, workers=args.workers, **settings
            )
        row = {
            "preset": preset,
            "reads": sim.n_reads,
            "messages": sim.n_reads + sim.trajectory.t_s.shape[0] + 1,
            "gen_wall": gen_wall,
            "gen_cpu": gen_cpu,
        }
        print(f"{preset}: {sim.n_reads} reads in {gen_wall:.1f} s wall, {gen_cpu:.1f} s CPU", file=sys.stderr)
        if not args.no_write:
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp)
                _timed(_write_json_files, sim, out)
                if not args.no_csv:
                    _, row["csv_wall"], row["csv_cpu"] = _timed(write_csv, sim, out / "pass.csv", board())
                    row["csv_mb"] = (out / "pass.csv").stat().st_size / 1e6
                    (out / "pass.csv").unlink()
                    print(f"{preset}: pass.csv in {row['csv_wall']:.1f} s", file=sys.stderr, flush=True)
                _, row["mcap_wall"], row["mcap_cpu"] = _timed(write_mcap, sim, out / "pass.mcap", board())
                row["mcap_mb"] = (out / "pass.mcap").stat().st_size / 1e6
                print(f"{preset}: pass.mcap in {row['mcap_wall']:.1f} s", file=sys.stderr, flush=True)
                if args.baseline:
                    _, row["former_wall"], row["former_cpu"] = _timed(_former_mcap, sim, out / "former.mcap")
                    row["same_bytes"] = _sha256(out / "former.mcap") == _sha256(out / "pass.mcap")
                    print(
                        f"{preset}: former pass.mcap in {row['former_wall']:.1f} s, same bytes: {row['same_bytes']}",
                        file=sys.stderr,
                        flush=True,
                    )
        rows.append(row)
        del sim

    def cell(row: dict, key: str, fmt: str) -> str:
        return format(row[key], fmt) if key in row else "-"

    def pair(row: dict, wall: str, cpu: str) -> str:
        return f"{cell(row, wall, '.1f')} ({cell(row, cpu, '.1f')})" if wall in row else "-"

    peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # ru_maxrss is in KiB on Linux
    extra = "".join(f" --set {o}" for o in args.overrides)
    flags = f"{' --no-write' if args.no_write else ''}{' --no-csv' if args.no_csv else ''}"
    flags += " --baseline" if args.baseline else ""
    lines = [
        "Command: `.venv/bin/python tests/benchmarks/bench_simulator.py "
        f"--presets {' '.join(args.presets)}{extra} --workers {args.workers}{flags}` "
        f"(seed {args.seed}; {platform.python_implementation()} {platform.python_version()}, "
        f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the end, "
        f"run {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; peak RSS {peak_gb:.1f} GB).",
        "Seconds as wall (CPU of this process and its workers); the machine was shared with other work, "
        "so wall time can exceed CPU time. reads/s: simulate + pass.mcap, per wall second.",
        "",
        "| preset | reads | generate s | pass.mcap s | simulate + pass.mcap s | reads/s | mcap MB "
        "| pass.csv s | csv MB | former pass.mcap s | same bytes |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        total_wall = r["gen_wall"] + r.get("mcap_wall", 0.0)
        total_cpu = r["gen_cpu"] + r.get("mcap_cpu", 0.0)
        same = {True: "yes", False: "**no**"}.get(r.get("same_bytes"), "-")  # type: ignore[call-overload]
        lines.append(
            f"| {r['preset']} | {r['reads']:,} | {pair(r, 'gen_wall', 'gen_cpu')} | "
            f"{pair(r, 'mcap_wall', 'mcap_cpu')} | {total_wall:.1f} ({total_cpu:.1f}) | "
            f"{r['reads'] / max(total_wall, 1e-9):,.0f} | {cell(r, 'mcap_mb', '.0f')} | "
            f"{pair(r, 'csv_wall', 'csv_cpu')} | {cell(r, 'csv_mb', '.0f')} | "
            f"{pair(r, 'former_wall', 'former_cpu')} | {same} |"
        )
    body = "\n".join(lines)
    print(body)
    if not args.no_report:
        print(f"wrote {replace_block('benchmarks.md', 'simulator', body)}", file=sys.stderr)


if __name__ == "__main__":
    main()
