"""The efficiency factor of ``shelfscan plan``: how far ``auto``'s errors stand above the Cramér-Rao bound.

    .venv/bin/python tests/benchmarks/bench_planning_efficiency.py
        [--presets mrl-3d,adarf,3dloc-free,3dloc-multipath,3dloc-metal-wall] [--seeds 1-10]
        [--set KEY=VALUE ...] [--label NAME] [--store]

For each preset and seed: simulate, localize with ``auto`` exactly as the service does, and for every
located tag divide its signed error on each map axis by that axis's bound from the pass's own reads
(``shelfscan.sim.crlb.tag_crlb_m``; axes the reads cannot resolve are left out). If an estimator's
error on an axis is ``N(0, (eta * bound)^2)``, then ``E[(error / bound)^2] = eta^2``, so

    eta = sqrt(mean over tags and axes of (error / bound)^2)

is the factor that turns a predicted bound into a predicted sigma. ``aisle`` and ``warehouse`` are
refused: the plan's predictions are checked on them (``bench_planning.py``), so the factor must not
come from them. ``--store`` writes the factor, per-preset values and the command into
``services/shelfscan/planning/efficiency.json`` under ``--label`` and makes it the factor of the
frequency regime it names (``fixed`` or ``hopping``); the raw ratios go to ``build/bench/``. Not collected by pytest.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from collections.abc import Sequence
from datetime import date
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import replace_block
from _seeds import parse_seeds
from planning_runs import auto_tag_errors
from shelfscan.errors import InputError
from shelfscan.localize.registry import installed
from shelfscan.sim import preset_config
from shelfscan.sim.config import parse_override

ROOT = Path(__file__).resolve().parents[2]
STORE = ROOT / "services" / "shelfscan" / "planning" / "efficiency.json"
DEFAULT_PRESETS = "mrl-3d,adarf,3dloc-free,3dloc-multipath,3dloc-metal-wall"
CHECKED_PRESETS = {"aisle", "warehouse"}


def progress(message: str) -> None:
    print(f"[bench_planning_efficiency {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def ratios(error_m: np.ndarray, bound_m: np.ndarray) -> np.ndarray:
    """``error / bound`` on every axis whose bound is finite and positive, flattened."""
    e, b = np.asarray(error_m, float).reshape(-1), np.asarray(bound_m, float).reshape(-1)
    ok = np.isfinite(b) & (b > 0) & np.isfinite(e)
    return e[ok] / b[ok]


def efficiency(r: np.ndarray) -> float:
    """``sqrt(mean(r^2))`` (module docstring); NaN without ratios."""
    return float(np.sqrt(np.mean(np.square(r)))) if r.size else float("nan")


def stored_table(stored: dict) -> str:
    """Every stored measurement: per preset and per plugin, and which one each regime uses."""
    lines = []
    for label, m in stored["measurements"].items():
        sets = " ".join(f"--set {k}={v}" for k, v in m["overrides"].items()) or "none"
        lines.append(
            f"**{label}** (seeds {m['seeds']}, overrides: {sets}; {m['measured']}): `{m['command']}`\n"
        )
        lines.append(
            "| presets / plugin | tags located / read | resolved axes scored | eta | median abs(error / bound) |"
        )
        lines.append("|---|---|---|---|---|")
        for preset, v in m["presets"].items():
            lines.append(
                f"| {preset} | {v['tags_located']}/{v['tags_read']} | {v['axes_scored']} | {v['eta']:.3g} "
                f"| {v['median_abs_ratio']:.3g} |"
            )
        for plugin, v in m.get("per_plugin", {}).items():
            lines.append(f"| plugin {plugin}, every preset | - | {v['axes_scored']} | {v['eta']:.3g} | - |")
        lines.append(f"| **all of auto's tags** | - | - | **{m['factor']:.3g}** | - |\n")
    uses = "; ".join(
        f"`{regime}` plans: {c['measurement']}, {c.get('plugin') or 'all tags'}"
        for regime, c in sorted(stored["regimes"].items())
    )
    lines.append(f"Used: {uses}.")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--presets", default=DEFAULT_PRESETS)
    parser.add_argument("--seeds", default="1-10", help="seed range, e.g. 1-10 (development seeds)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--label", default="default", help="name the stored factor goes under")
    parser.add_argument(
        "--plugin",
        default=None,
        help="with --store: the plan of that regime uses this plugin's factor (the method auto runs there); "
        "default: all of auto's tags pooled",
    )
    parser.add_argument(
        "--store",
        metavar="REGIME",
        choices=("fixed", "hopping"),
        help=f"write the factor into {STORE.relative_to(ROOT)} and make it the one plans of that frequency regime use",
    )
    parser.add_argument(
        "--write-docs",
        action="store_true",
        help="only render the stored measurements into docs/planning.md (block planning-efficiency)",
    )
    args = parser.parse_args(argv)
    if args.write_docs:
        replace_block("planning.md", "planning-efficiency", stored_table(json.loads(STORE.read_text())))
        progress("wrote block planning-efficiency of docs/planning.md")
        return 0
    presets = [p for p in args.presets.split(",") if p]
    refused = sorted(set(presets) & CHECKED_PRESETS)
    if refused:
        parser.error(f"{', '.join(refused)}: the plan is checked on these; the factor must come from others")
    try:
        overrides = dict(parse_override(t) for t in args.overrides)
        for p in presets:
            preset_config(p, **overrides)
    except InputError as exc:
        parser.error(str(exc))
    seeds = parse_seeds(args.seeds)
    registry = installed()
    command = "python tests/benchmarks/bench_planning_efficiency.py" + "".join(
        f" {shlex.quote(a)}" for a in (sys.argv[1:] if argv is None else argv)
    )
    started = time.perf_counter()
    per_preset: dict[str, dict] = {}
    pooled: list[np.ndarray] = []
    by_plugin: dict[str, list[np.ndarray]] = {}
    raw: dict[str, list] = {}
    for preset in presets:
        rs, located, read = [], 0, 0
        for seed in seeds:
            run = auto_tag_errors(preset, seed, registry, overrides)
            r = ratios(run.error_m, run.bound_m)
            rs.append(r)
            for name in set(run.plugins):
                rows = np.array([p == name for p in run.plugins])
                by_plugin.setdefault(name, []).append(ratios(run.error_m[rows], run.bound_m[rows]))
            located += len(run.epcs)
            read += run.tags_read
            progress(
                f"{preset} seed {seed}: {len(run.epcs)}/{run.tags_read} located, eta so far {efficiency(np.concatenate(rs)):.2f}"
            )
        r = np.concatenate(rs) if rs else np.zeros(0)
        pooled.append(r)
        raw[preset] = r.tolist()
        per_preset[preset] = {
            "eta": round(efficiency(r), 4),
            "median_abs_ratio": round(float(np.median(np.abs(r))), 4) if r.size else None,
            "axes_scored": int(r.size),
            "tags_located": located,
            "tags_read": read,
        }
    r_all = np.concatenate(pooled) if pooled else np.zeros(0)
    eta = efficiency(r_all)
    minutes = (time.perf_counter() - started) / 60
    result = {
        "factor": round(eta, 4),
        "definition": "sqrt(mean((error / crlb)^2)) over located tags and resolved map axes, method auto",
        "presets": per_preset,
        "per_plugin": {
            name: {
                "eta": round(efficiency(np.concatenate(rs)), 4),
                "axes_scored": int(sum(r.size for r in rs)),
            }
            for name, rs in sorted(by_plugin.items())
        },
        "seeds": args.seeds,
        "overrides": {k: v for k, v in overrides.items()},
        "command": f".venv/bin/{command}",
        "measured": date.today().isoformat(),
        "minutes": round(minutes, 1),
    }
    print(json.dumps(result, indent=2))
    out = ROOT / "build" / "bench" / f"planning-efficiency-{args.label}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"summary": result, "ratios": raw}))
    progress(f"raw ratios in {out.relative_to(ROOT)}")
    if args.store:
        stored = json.loads(STORE.read_text()) if STORE.exists() else {"regimes": {}, "measurements": {}}
        stored["measurements"][args.label] = result
        stored["regimes"][args.store] = {"measurement": args.label, "plugin": args.plugin}
        STORE.write_text(json.dumps(stored, indent=2) + "\n")
        progress(f"stored under {args.label!r} in {STORE.relative_to(ROOT)}, used for {args.store} plans")
    return 0


if __name__ == "__main__":
    sys.exit(main())
