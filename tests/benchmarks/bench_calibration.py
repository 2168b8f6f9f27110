"""How well the core's pass calibration recovers the simulator's true reader phase offsets.

    .venv/bin/python tests/benchmarks/bench_calibration.py [--presets aisle,mrl-3d,3dloc-multipath] [--set KEY=VALUE]
        [--seeds 1-20] [--held-out 21-40] [--no-write]
    .venv/bin/python tests/benchmarks/bench_calibration.py --nights 1-12 [--reader-seed 1000]

For each preset and seed it simulates a pass, builds the plugin input as the service does
(``shelfscan.localize.prepare.build_pass_data``) and calibrates it
(``shelfscan.localize.calibration``) three ways: from the layout's reference tags (where it has
them), by self-calibration with the reference tags removed from the layout, and with the first
reference tag's surveyed position moved by 30 cm along the track and, separately, in depth (is it
flagged?). Each estimate is compared with truth.json's ``reader.phase_offset_rad`` per (port,
channel), after removing the gauge constant per antenna (the circular mean difference) and, where
the estimate is mod pi, modulo pi. Seeds of ``--seeds`` are development seeds, those of
``--held-out`` are reported separately as held out.

Real reads (AdaRF data set 1 from ``SHELFSCAN_ADARF_DIR`` or ``--adarf``, skipped when absent) have no true offsets:
there the reference is an oracle calibration from all three tags at their true positions, and
self-calibration is compared with it.

Tables go to stdout and the ``calibration`` block of docs/accuracy.md; progress to stderr. Not
collected by pytest.
"""

from __future__ import annotations

import argparse
import copy
import shlex
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import replace_block
from _seeds import parse_seeds
from accuracy_data import ADARF_DIR, adarf_passes
from shelfscan.localize.api import PassCalibration
from shelfscan.localize.calibration import (
    CalibrationParams,
    calibrate,
    reference_calibration,
    self_calibration,
)
from shelfscan.localize.prepare import build_pass_data
from shelfscan.sim import simulate
from shelfscan.sim.config import parse_override

PRESETS = ("aisle", "mrl-3d", "3dloc-multipath")
MOVES_M = (0.30, 1.0)


def gauge_free_errors(
    cal: PassCalibration, ports: list[int], true_hz: np.ndarray, true_rad: dict[int, np.ndarray]
) -> np.ndarray:
    """|estimate - truth| per calibrated cell, gauge per port removed, mod the estimate's modulus."""
    scale = 2 * np.pi / cal.modulus_rad
    errors = []
    for port in ports:
        rows = np.flatnonzero(cal.antenna_port == port)
        if rows.size == 0:
            continue
        idx = np.searchsorted(true_hz, cal.frequency_hz[rows])
        delta = scale * (cal.offset_rad[rows] - true_rad[port][idx])
        g = np.angle(np.sum(np.exp(1j * delta)))
        errors.append(np.abs(np.angle(np.exp(1j * (delta - g)))) / scale)
    return np.concatenate(errors) if errors else np.zeros(0)


class Rows:
    """Accumulates per (preset, seed set, variant) the errors, sigmas, cell shares and flags."""

    def __init__(self) -> None:
        self.data: dict[tuple[str, str, str], dict[str, list]] = defaultdict(lambda: defaultdict(list))

    def add(self, key: tuple[str, str, str], **values: object) -> None:
        for name, value in values.items():
            self.data[key][name].append(value)

    def table(self) -> str:
        lines = [
            "| preset | seeds | source | passes | cells calibrated | modulus | median error (rad) | P90 error (rad) "
            "| median sigma (rad) | median error / sigma | moved reference tag flagged | s / pass |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for (preset, seeds, variant), d in self.data.items():
            err = np.concatenate(d["errors"]) if d["errors"] else np.zeros(0)
            sig = np.concatenate(d["sigmas"]) if d["sigmas"] else np.zeros(0)
            ratio = err / np.maximum(sig, 1e-12) if err.size else err
            moduli = sorted({"pi" if m < 4 else "2 pi" for m in d["modulus"]})
            flagged = d.get("flagged")
            lines.append(
                f"| {preset} | {seeds} | {variant} | {len(d['seconds'])} "
                f"| {sum(d['calibrated'])}/{sum(d['cells'])} ({100 * sum(d['calibrated']) / max(sum(d['cells']), 1):.0f} %) "
                f"| {', '.join(moduli) or '-'} "
                f"| {_q(err, 50)} | {_q(err, 90)} | {_q(sig, 50)} | {_q(ratio, 50, 1)} "
                f"| {f'{sum(flagged)}/{len(flagged)}' if flagged else '-'} "
                f"| {np.mean(d['seconds']):.1f} |"
            )
        return "\n".join(lines)


def _q(values: np.ndarray, pct: float, digits: int = 3) -> str:
    return f"{np.percentile(values, pct):.{digits}f}" if values.size else "-"


def _score(rows: Rows, key, cal, ports, true_hz, true_rad, cells: int, seconds: float, **extra) -> None:  # type: ignore[no-untyped-def]
    err = gauge_free_errors(cal, ports, true_hz, true_rad)
    rows.add(
        key,
        errors=err,
        sigmas=cal.sigma_rad,
        calibrated=int(cal.offset_rad.size),
        cells=cells,
        modulus=cal.modulus_rad,
        seconds=seconds,
        **extra,
    )


def run_sim(
    presets: list[str], seeds: dict[str, list[int]], rows: Rows, overrides: dict[str, object] | None = None
) -> None:
    for preset in presets:
        for label, seed_list in seeds.items():
            for seed in seed_list:
                print(f"calibration: {preset} seed {seed}", file=sys.stderr, flush=True)
                sim = simulate(preset, seed, **(overrides or {}))
                reader = sim.truth["reader"]
                true_hz = np.asarray(reader["channels_hz"], dtype=float)
                true_rad = {int(p): np.asarray(v, dtype=float) for p, v in reader["phase_offset_rad"].items()}
                ports = sorted(true_rad)
                reads = sim.reads
                cells = len(
                    set(
                        zip(
                            reads["antenna_port"].tolist(),
                            np.rint(reads["frequency_hz"] / 1e3).tolist(),
                            strict=True,
                        )
                    )
                )
                refs = sim.layout.get("reference_tags", [])
                if refs:
                    data = build_pass_data(sim.pass_id, reads, sim.layout)
                    # the shipped fit, then each part taken away; the ablations are not smoothed
                    # over frequency, so that each row differs from the next by one part
                    plain = {"smooth_over_frequency": False}
                    for variant, params in (
                        ("reference_tags", CalibrationParams()),
                        ("reference_tags, not smoothed over frequency", CalibrationParams(**plain)),
                        (
                            "reference_tags, direct path only (no planes, no drift)",
                            CalibrationParams(model_surfaces=(), solve_drift=False, **plain),
                        ),
                        (
                            "reference_tags, shelf back but no drift",
                            CalibrationParams(solve_drift=False, **plain),
                        ),
                        (
                            "reference_tags, floor and opposite rack modelled too",
                            CalibrationParams(model_surfaces=("shelf_back", "floor", "other"), **plain),
                        ),
                    ):
                        t = time.perf_counter()
                        cal = reference_calibration(data, params)
                        _score(
                            rows,
                            (preset, label, variant),
                            cal,
                            ports,
                            true_hz,
                            true_rad,
                            cells,
                            time.perf_counter() - t,
                        )
                    for move_m, axis, name in (
                        (MOVES_M[0], 0, "along track"),
                        (MOVES_M[0], 1, "in depth"),
                        (MOVES_M[1], 0, "along track"),
                    ):
                        layout = copy.deepcopy(sim.layout)
                        layout["reference_tags"][0]["position_m"][axis] += move_m
                        moved = build_pass_data(sim.pass_id, reads, layout)
                        t = time.perf_counter()
                        cal = reference_calibration(moved, CalibrationParams(smooth_over_frequency=False))
                        flagged = cal.outlier_reference_epcs == (
                            str(layout["reference_tags"][0]["epc"]).upper(),
                        )
                        _score(
                            rows,
                            (preset, label, f"reference_tags, one moved {100 * move_m:.0f} cm {name}"),
                            cal,
                            ports,
                            true_hz,
                            true_rad,
                            cells,
                            time.perf_counter() - t,
                            flagged=flagged,
                        )
                bare = {k: v for k, v in sim.layout.items() if k != "reference_tags"}
                data = build_pass_data(sim.pass_id, reads, bare)
                t = time.perf_counter()
                cal = self_calibration(data)
                variant = "self (reference tags removed)" if refs else "self"
                _score(
                    rows,
                    (preset, label, variant),
                    cal,
                    ports,
                    true_hz,
                    true_rad,
                    cells,
                    time.perf_counter() - t,
                )


def run_adarf(rows: Rows, root: Path) -> bool:
    found = False
    for real in adarf_passes(root):
        found = True
        print(f"calibration: adarf {real.name}", file=sys.stderr, flush=True)
        oracle_layout = dict(real.layout)
        oracle_layout["reference_tags"] = [{"epc": e, "position_m": p} for e, p in real.truth["tags"].items()]
        oracle = reference_calibration(build_pass_data(real.name, real.reads, oracle_layout))
        ports = sorted({int(p) for p in oracle.antenna_port})
        true_hz = np.sort(np.unique(oracle.frequency_hz))
        true_rad = {}
        for port in ports:
            rows_p = np.flatnonzero(oracle.antenna_port == port)
            order = np.argsort(oracle.frequency_hz[rows_p])
            true_rad[port] = oracle.offset_rad[rows_p][order]
        cells = len(true_hz) * len(ports)
        rows.add(
            ("adarf-d1 (real)", "6 passes", "oracle: all tags as reference tags at their true positions"),
            errors=np.zeros(0),
            sigmas=oracle.sigma_rad,
            calibrated=int(oracle.offset_rad.size),
            cells=cells,
            modulus=oracle.modulus_rad,
            seconds=0.0,
        )
        t = time.perf_counter()
        cal = self_calibration(build_pass_data(real.name, real.reads, real.layout))
        if cal.modulus_rad != oracle.modulus_rad:  # compare mod the coarser of the two
            cal = PassCalibration(**{**cal.__dict__, "modulus_rad": max(cal.modulus_rad, oracle.modulus_rad)})
        _score(
            rows,
            ("adarf-d1 (real)", "6 passes", "self, against the oracle"),
            cal,
            ports,
            true_hz,
            true_rad,
            cells,
            time.perf_counter() - t,
        )
    return found


def run_nights(seeds: list[int], reader_seed: int) -> str:
    """One reader over successive nights: each pass calibrated with the previous result as its prior.

    The passes are ``aisle`` passes of ``seeds`` sharing the simulator's ``reader_seed`` (one reader,
    its cables untouched), as the service does it (``calibrate(data, prior)``), once from the
    reference tags and once by self-calibration (reference tags left out of the layout).
    """
    lines = [
        "| night | seed | reference tags: this pass alone | reference tags: chained | chained sigma "
        "| self: this pass alone | self: chained | chained sigma |",
        "|---|---|---|---|---|---|---|---|",
    ]
    prior: dict[str, PassCalibration | None] = {"ref": None, "self": None}
    for night, seed in enumerate(seeds, 1):
        print(f"calibration: nights, aisle seed {seed}", file=sys.stderr, flush=True)
        sim = simulate("aisle", seed, reader_seed=reader_seed)
        reader = sim.truth["reader"]
        true_hz = np.asarray(reader["channels_hz"], dtype=float)
        true_rad = {int(p): np.asarray(v, dtype=float) for p, v in reader["phase_offset_rad"].items()}
        ports = sorted(true_rad)
        cells = []
        for mode, layout in (
            ("ref", sim.layout),
            ("self", {k: v for k, v in sim.layout.items() if k != "reference_tags"}),
        ):
            data = build_pass_data(sim.pass_id, sim.reads, layout)
            alone = calibrate(data)
            chained = calibrate(data, prior=prior[mode])
            prior[mode] = chained
            e_alone = gauge_free_errors(alone, ports, true_hz, true_rad)
            e_chained = gauge_free_errors(chained, ports, true_hz, true_rad)
            cells += [
                f"{np.median(e_alone):.2f}",
                f"{np.median(e_chained):.2f} (P90 {np.percentile(e_chained, 90):.2f})",
                f"{np.median(chained.sigma_rad):.2f}",
            ]
        lines.append(f"| {night} | {seed} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--presets", default=",".join(PRESETS))
    parser.add_argument("--seeds", default="1-20", help="development seeds")
    parser.add_argument("--held-out", default="21-40", help="held-out seeds ('' for none)")
    parser.add_argument(
        "--adarf",
        default=None if ADARF_DIR is None else str(ADARF_DIR),
        help="the AdaRF data set 1 folder (default: SHELFSCAN_ADARF_DIR)",
    )
    parser.add_argument("--no-write", action="store_true", help="do not update docs/accuracy.md")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="simulator override for every pass (docs/simulator.md), e.g. --set n_aisles=8",
    )
    parser.add_argument(
        "--nights",
        default="",
        help="instead: aisle seeds as successive nights of one reader (its prior carried over), e.g. 1-12",
    )
    parser.add_argument("--reader-seed", type=int, default=1000, help="the one reader of --nights")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    if args.nights:
        table = run_nights(parse_seeds(args.nights), args.reader_seed)
        command = "tests/benchmarks/bench_calibration.py " + shlex.join(
            sys.argv[1:] if argv is None else argv
        )
        body = (
            f"Command: `.venv/bin/python {command.strip()}` ({(time.perf_counter() - started) / 60:.1f} min)\n\n"
            "Median (and P90) |estimated - true| reader offset per (port, channel), gauge-free and mod pi, "
            "in rad; uniformly wrong offsets would give 0.79. Chained: calibrated with the previous night's "
            "result as the prior, as the service does for a robot's successive passes.\n\n" + table
        )
        print(body)
        if not args.no_write:
            replace_block("accuracy.md", "calibration-nights", body)
        return
    seeds = {f"{args.seeds} (development)": parse_seeds(args.seeds)}
    if args.held_out:
        seeds[f"{args.held_out} (held out)"] = parse_seeds(args.held_out)
    rows = Rows()
    run_sim([p for p in args.presets.split(",") if p], seeds, rows, dict(map(parse_override, args.set)))
    had_adarf = args.adarf is not None and run_adarf(rows, Path(args.adarf))
    command = "tests/benchmarks/bench_calibration.py " + shlex.join(sys.argv[1:] if argv is None else argv)
    minutes = (time.perf_counter() - started) / 60
    body = (
        f"Command: `.venv/bin/python {command.strip()}` ({minutes:.1f} min on this machine)\n\n"
        "Error: |estimated - true| reader offset per (port, channel) cell, after removing one constant per "
        "antenna (the gauge) and modulo pi where the estimate is mod pi. Cells calibrated: of the (port, "
        "carrier) cells the pass read. Sigma: the calibration's own one-sigma. Moved reference tag "
        "flagged: passes where exactly the moved tag (its surveyed position shifted as the row says) was "
        "flagged. AdaRF has no true offsets: its self-calibration is compared with an oracle calibration from "
        "all three tags at their true positions"
        + ("" if had_adarf else " (skipped: AdaRF data set 1 not given)")
        + ".\n\n"
        + rows.table()
    )
    print(body)
    if not args.no_write:
        replace_block("accuracy.md", "calibration", body)


if __name__ == "__main__":
    main()
