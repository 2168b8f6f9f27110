"""How far the core's track correction puts a drifting robot's antennas from their true positions.

    .venv/bin/python tests/benchmarks/bench_track.py [--preset warehouse] [--set KEY=VALUE ...]
        [--seeds 1-2] [--held-out 21-22] [--label NAME] [--no-write]

For each seed it simulates a pass, builds the plugin input as the service does
(``shelfscan.localize.prepare.build_pass_data``) and calibrates it (``shelfscan.localize.calibration``,
whose reference-tag fit measures the track: ``shelfscan.localize.track_correction``). It compares
every read's antenna position with the simulator's true one, as reported and on the measured
track; gives the reference tags' median phase residual on both, by which the calibration keeps
one; and the offsets' error against the simulator's (as ``bench_calibration.py`` scores it) for
the calibration as shipped. Seeds of ``--seeds`` are development seeds, those of ``--held-out``
are reported apart as held out.

The table goes to stdout and to the block ``track-<label>`` of docs/accuracy.md (the label
defaults to the preset); progress to stderr. Not collected by pytest.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import replace_block
from _seeds import parse_seeds
from bench_calibration import gauge_free_errors
from shelfscan.localize.calibration import CalibrationParams, calibrate, flatten_groups, measure_track
from shelfscan.localize.prepare import build_pass_data
from shelfscan.localize.track_correction import corrected_pass
from shelfscan.sim import simulate
from shelfscan.sim.config import parse_override


def antenna_errors_m(sim, data) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Per read of ``data``'s groups: the horizontal distance of its antenna from the true one."""
    t_all = np.asarray(sim.reads["t_s"])
    epc, port = np.asarray(sim.reads["epc"]), np.asarray(sim.reads["antenna_port"])
    rows: dict[tuple[str, int], list[int]] = {}
    for i in np.lexsort((t_all, port, epc)).tolist():  # each group's reads in time order, as grouped
        rows.setdefault((str(epc[i]), int(port[i])), []).append(i)
    out = []
    for g in data.groups:
        mine = np.asarray(rows[(g.epc, g.antenna_port)])
        out.append(np.linalg.norm(g.antenna_xyz_m[:, :2] - sim.true_antenna_xyz_m[mine, :2], axis=1))
    return np.concatenate(out) if out else np.zeros(0)


def one_pass(preset: str, seed: int, overrides: dict[str, object]) -> dict[str, float | bool]:
    sim = simulate(preset, seed, **overrides)
    data = build_pass_data(sim.pass_id, sim.reads, sim.layout)
    t = time.process_time()
    cal = calibrate(data)
    seconds = time.process_time() - t
    params = CalibrationParams()
    where = {r.epc: r.position_m for r in data.reference_tags}
    groups = [g for g in data.groups if g.epc in where and g.n > 0]
    track = measure_track(groups, where, data.sweeps, flatten_groups(groups, params.knee_dbm), params)
    reported = calibrate(data, params=CalibrationParams(correct_track=False))
    before = antenna_errors_m(sim, data)
    if track is None:
        measured, after = reported, before
    else:
        moved = replace(data, calibration=replace(reported, track_t_s=track.t_s, track_shift_m=track.shift_m))
        on_track = corrected_pass(moved)
        measured = calibrate(
            replace(on_track, calibration=None), params=CalibrationParams(correct_track=False)
        )
        after = antenna_errors_m(sim, on_track)
    truth = sim.truth["reader"]
    true_rad = {int(p): np.asarray(v, dtype=float) for p, v in truth["phase_offset_rad"].items()}
    offsets = gauge_free_errors(
        cal, sorted(true_rad), np.asarray(truth["channels_hz"], dtype=float), true_rad
    )

    def median_residual(c) -> float:  # type: ignore[no-untyped-def]
        res = c.residual_rad[np.isfinite(c.residual_rad)]
        return float(np.median(res)) if res.size else float("nan")

    return {
        "reads": float(before.size),
        "before_median": float(np.median(before)),
        "before_p90": float(np.percentile(before, 90)),
        "after_median": float(np.median(after)),
        "after_p90": float(np.percentile(after, 90)),
        "residual_reported": median_residual(reported),
        "residual_measured": median_residual(measured),
        "kept": cal.track_t_s is not None,
        "offsets_median": float(np.median(offsets)) if offsets.size else float("nan"),
        "offsets_p90": float(np.percentile(offsets, 90)) if offsets.size else float("nan"),
        "cpu_s": seconds,
    }


def table(results: list[tuple[str, int, dict]]) -> str:
    lines = [
        "| seeds | seed | reads | antenna error as reported, median / P90 (cm) | on the measured track (cm) "
        "| reference residual, reported / measured track (rad) | measured track kept "
        "| offsets' error as shipped, median / P90 (rad) | calibration CPU (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for label, seed, r in results:
        lines.append(
            f"| {label} | {seed} | {int(r['reads']):,} | {100 * r['before_median']:.1f} / {100 * r['before_p90']:.1f} "
            f"| {100 * r['after_median']:.1f} / {100 * r['after_p90']:.1f} "
            f"| {r['residual_reported']:.3f} / {r['residual_measured']:.3f} | {'yes' if r['kept'] else 'no'} "
            f"| {r['offsets_median']:.3f} / {r['offsets_p90']:.3f} | {r['cpu_s']:.1f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="warehouse")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--seeds", default="1-2")
    parser.add_argument("--held-out", default="21-22")
    parser.add_argument("--label", default=None)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    overrides = dict(parse_override(o) for o in args.overrides)
    groups = {"development": parse_seeds(args.seeds) if args.seeds else []}
    groups["held out"] = parse_seeds(args.held_out) if args.held_out else []
    results = []
    for label, seeds in groups.items():
        for seed in seeds:
            print(f"bench_track: {args.preset} seed {seed}", file=sys.stderr, flush=True)
            results.append((label, seed, one_pass(args.preset, seed, overrides)))
    command = shlex.join([".venv/bin/python", "tests/benchmarks/bench_track.py", *(argv or sys.argv[1:])])
    settings = ", ".join(f"{k}={v}" for k, v in overrides.items()) or "as the preset is"
    body = f"Command: `{command}`\n\n`{args.preset}` ({settings}).\n\n{table(results)}"
    print(body)
    if not args.no_write:
        replace_block("accuracy.md", f"track-{args.label or args.preset}", body)


if __name__ == "__main__":
    main()
