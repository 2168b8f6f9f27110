"""shelfml on simulated passes and the real AdaRF data (not a pytest test).

    .venv/bin/python plugins/shelfml/bench_shelfml.py sim PRESET SEEDS [every=N] [cal=truth|core|self|none]
        [surfaces=on|off] [p_KEY=VALUE ...] [plugins=shelfml,hologram]
    .venv/bin/python plugins/shelfml/bench_shelfml.py adarf DATA_DIR [p_KEY=VALUE ...] [plugins=shelfml,hologram]

``SEEDS`` is ``1-5`` or ``21,22``. sim: the pass through ``build_pass_data``, then the site geometry
a localizer gets from the core (``slots`` from layout.json; ``surfaces`` from layout.json, or for
``aisle``/``warehouse`` the planes the preset builds when the layout does not list them yet) and a
``PassCalibration``: ``cal=truth`` the simulator's true reader offsets (truth.json ``reader``),
``cal=core`` the service's own pass calibration (reference tags, else self-calibration),
``cal=self`` self-calibration with the reference tags left out, ``cal=none`` none. ``every=N`` locates every N-th tag only (all reference tags stay in). Prints per-tag
3D and per-axis |error| (median, P90), tags located, sigma honesty (share within 2 and 3 sigma per
axis, median sigma / median |error|), item slot-probability calibration and CPU reads/s.
adarf: the real passes (truth.json beside each; no slots, no surfaces): along-track and depth errors.
"""

from __future__ import annotations

import csv
import dataclasses
import gzip
import json
import sys
import time
from pathlib import Path

import numpy as np
from shelfscan.localize.api import PassCalibration, SlotBox, Surface
from shelfscan.localize.calibration import calibrate, known_offsets
from shelfscan.localize.prepare import build_pass_data
from shelfscan.localize.registry import installed
from shelfscan.passes.table import make_table


def _value(text: str) -> object:
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def layout_slots(layout: dict) -> tuple[SlotBox, ...]:
    return tuple(
        SlotBox(s["slot_id"], s.get("aisle_id"), np.asarray(s["min_m"], float), np.asarray(s["max_m"], float))
        for s in layout.get("slots", [])
    )


def layout_surfaces(layout: dict, preset: str, config: dict) -> tuple[Surface, ...]:
    nan3 = np.full(3, np.nan)
    if "surfaces" in layout:
        return tuple(
            Surface(
                s["surface_id"],
                s["kind"],
                np.asarray(s["point_m"], float),
                np.asarray(s["normal"], float),
                np.asarray(s.get("min_m", nan3), float),
                np.asarray(s.get("max_m", nan3), float),
                float(s.get("reflection", np.nan)),
            )
            for s in layout["surfaces"]
        )
    if preset not in ("aisle", "warehouse"):
        return ()
    # the planes shelving.py builds for aisle 1's +y face: floor, metal shelf back, the rack across
    return (
        Surface("floor", "floor", np.zeros(3), np.array([0.0, 0.0, 1.0]), nan3, nan3, config["floor_gamma"]),
        Surface(
            "A01-back",
            "shelf_back",
            np.array([0.0, 1.4, 0.0]),
            np.array([0.0, -1.0, 0.0]),
            nan3,
            nan3,
            config["metal_gamma"],
        ),
        Surface(
            "A01-across",
            "other",
            np.array([0.0, -0.9, 0.0]),
            np.array([0.0, 1.0, 0.0]),
            nan3,
            nan3,
            config["wall_gamma"],
        ),
    )


def truth_calibration(truth: dict) -> PassCalibration:
    reader = truth["reader"]
    offsets = {int(port): np.asarray(v, float) for port, v in reader["phase_offset_rad"].items()}
    return known_offsets(np.asarray(reader["channels_hz"], float), offsets)


def pass_calibration(source: str, sim, truth: dict) -> PassCalibration | None:
    """``truth``: the simulator's offsets; ``core``: what the service computes (reference tags, else
    self-calibration) on the whole pass; ``self``: self-calibration with the reference tags left out
    of the layout; ``none``: no calibration."""
    if source == "truth":
        return truth_calibration(truth)
    if source == "none":
        return None
    layout = sim.layout
    if source == "self":
        layout = {k: v for k, v in layout.items() if k != "reference_tags"}
    elif source != "core":
        sys.exit(f"cal={source}: expected truth, core, self or none")
    return calibrate(build_pass_data(sim.pass_id, sim.reads, layout))


def _run(name: str, data, plugin_params: dict):
    plugin = installed().get(name)
    params = plugin.cls.Params(**(plugin_params if name == "shelfml" else {}))
    start = time.process_time()
    result = plugin.cls().localize(data, params)
    return result, time.process_time() - start


def _report(label: str, rows: list, n_total: int, cpu_s: float, n_reads: int, slot_rows: list) -> None:
    n = len(rows)
    print(
        f"  {label}: located {n}/{n_total} ({100 * n / max(n_total, 1):.1f} %), {cpu_s:.1f} s CPU, "
        f"{n_reads / max(cpu_s, 1e-9):.0f} reads/s"
    )
    if not n:
        return
    err = np.array([r[0] for r in rows])
    sig = np.array([r[1] for r in rows])
    e3 = np.linalg.norm(err, axis=1) * 100
    med, p90 = np.median(np.abs(err), axis=0) * 100, np.percentile(np.abs(err), 90, axis=0) * 100
    print(f"    3D median {np.median(e3):.1f} cm, P90 {np.percentile(e3, 90):.1f} cm")
    print(
        f"    per axis median x/y/z {med[0]:.1f} / {med[1]:.1f} / {med[2]:.1f} cm, "
        f"P90 {p90[0]:.1f} / {p90[1]:.1f} / {p90[2]:.1f} cm"
    )
    z = np.abs(err) / np.maximum(sig, 1e-9)
    w2, w3 = np.mean(z <= 2, axis=0) * 100, np.mean(z <= 3, axis=0) * 100
    sharp = np.median(sig, axis=0) / np.maximum(np.median(np.abs(err), axis=0), 1e-9)
    print(
        f"    within 2 sigma x/y/z {w2[0]:.0f} / {w2[1]:.0f} / {w2[2]:.0f} %, within 3 sigma "
        f"{w3[0]:.0f} / {w3[1]:.0f} / {w3[2]:.0f} %, median sigma / median |error| "
        f"{sharp[0]:.2f} / {sharp[1]:.2f} / {sharp[2]:.2f}"
    )
    if slot_rows:
        p_true = np.array([r[0] for r in slot_rows])
        p_assigned = np.array([r[1] for r in slot_rows])
        there = np.array([r[2] for r in slot_rows])
        top_ok = np.array([r[3] for r in slot_rows])
        print(
            f"    items {len(slot_rows)}: argmax slot = true slot {100 * top_ok.mean():.1f} %, "
            f"median P(true slot) {np.median(p_true):.3f}"
        )
        bins = [0, 0.05, 0.2, 0.5, 0.8, 0.95, 1.0001]
        parts = []
        for lo, hi in zip(bins[:-1], bins[1:]):
            sel = (p_assigned >= lo) & (p_assigned < hi)
            if sel.any():
                parts.append(
                    f"[{lo:.2f},{min(hi, 1):.2f}): n={sel.sum()} truly there {100 * there[sel].mean():.0f} %"
                )
        print("    P(assigned slot) calibration: " + "; ".join(parts))
        misplaced = ~there
        print(
            f"    report: misplaced flagged (P<0.05) {np.sum(p_assigned < 0.05)}, of which truly misplaced "
            f"{np.sum((p_assigned < 0.05) & misplaced)}; truly misplaced {misplaced.sum()}; in place (P>0.95) "
            f"{np.sum(p_assigned > 0.95)}, of which wrong {np.sum((p_assigned > 0.95) & misplaced)}; uncertain "
            f"{np.sum((p_assigned >= 0.05) & (p_assigned <= 0.95))}"
        )


def sim_bench(preset: str, seeds: list[int], opts: dict, plugin_params: dict, plugins: list[str]) -> None:
    from shelfscan.sim import simulate

    every = int(opts.get("every", 1))
    rows = {p: [] for p in plugins}
    slot_rows = {p: [] for p in plugins}
    cpu = {p: 0.0 for p in plugins}
    n_reads = 0
    n_total = 0
    sets = {k[4:]: _value(v) for k, v in opts.items() if k.startswith("set_")}
    for seed in seeds:
        sim = simulate(preset, seed, **sets)
        truth = sim.truth
        epcs_all = sorted(set(truth["tags"]) - {r["epc"] for r in sim.layout.get("reference_tags", [])})
        wanted = epcs_all[::every]
        data = build_pass_data(sim.pass_id, sim.reads, sim.layout, epcs=wanted)
        cal = pass_calibration(opts.get("cal", "truth"), sim, truth)
        surfaces = (
            layout_surfaces(sim.layout, preset, truth["config"]) if opts.get("surfaces", "on") == "on" else ()
        )
        data = dataclasses.replace(data, slots=layout_slots(sim.layout), surfaces=surfaces, calibration=cal)
        refs = {r.epc for r in data.reference_tags}
        targets = set(data.epcs()) & set(truth["tags"])
        n_total += len(targets)
        n_reads += sum(g.n for g in data.groups if g.epc not in refs)
        item_truth = truth["items"]
        for p in plugins:
            result, s = _run(p, data, plugin_params)
            cpu[p] += s
            for t in result.tags:
                if t.epc in targets:
                    rows[p].append(
                        (np.asarray(t.position_m) - np.asarray(truth["tags"][t.epc]), np.asarray(t.sigma_m))
                    )
            for it in result.items:
                if it.slot_probabilities is None or it.item_id not in item_truth:
                    continue
                true_slot = item_truth[it.item_id]["slot_id"]
                assigned = data.items[it.item_id].slot_id
                probs = it.slot_probabilities
                top = max(probs, key=probs.get) if probs else None
                slot_rows[p].append(
                    (
                        probs.get(true_slot, 0.0),
                        probs.get(assigned, 0.0),
                        true_slot == assigned,
                        top == true_slot,
                    )
                )
        print(f"seed {seed} done", file=sys.stderr, flush=True)
    print(
        f"{preset}, seeds {seeds}, every {every}, cal={opts.get('cal', 'truth')}, surfaces={opts.get('surfaces', 'on')}, "
        f"params {plugin_params}: {n_total} tags, {n_reads} reads"
    )
    for p in plugins:
        _report(p, rows[p], n_total, cpu[p], n_reads, slot_rows[p])


def load_csv(path: Path):
    with gzip.open(path, "rt") as handle:
        rows = list(csv.DictReader(handle))
    cols = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    table = make_table(
        {
            "t_s": cols["timestamp_s"].astype(float),
            "epc": cols["epc"],
            "antenna_port": cols["antenna_port"].astype(int),
            "phase_rad": cols["phase_rad"].astype(float),
            "rssi_dbm": cols["rssi_dbm"].astype(float),
            "frequency_hz": cols["frequency_hz"].astype(float),
            "antenna_x_m": cols["antenna_x_m"].astype(float),
            "antenna_y_m": cols["antenna_y_m"].astype(float),
            "antenna_z_m": cols["antenna_z_m"].astype(float),
        }
    )
    layout_path = path.parent / "layout.json"
    layout = json.loads(layout_path.read_text()) if layout_path.exists() else {}
    return build_pass_data(path.parent.name, table, layout)


def adarf_bench(data_dir: Path, plugin_params: dict, plugins: list[str]) -> None:
    if not data_dir.exists():
        print(f"skipped: {data_dir} is absent", file=sys.stderr)
        return
    stats = {p: ([], []) for p in plugins}
    n_total = 0
    for pass_csv in sorted(data_dir.glob("*/pass.csv.gz")):
        truth = json.loads((pass_csv.parent / "truth.json").read_text())["tags"]
        data = load_csv(pass_csv)
        sweep = max(data.sweeps, key=lambda s: s.length_m)
        n_total += len(set(truth) & set(data.epcs()))

        def depth(p, sweep=sweep):
            o = np.asarray(p) - sweep.start_m
            return float(np.linalg.norm(o - (o @ sweep.direction) * sweep.direction))

        for p in plugins:
            result, _ = _run(p, data, plugin_params)
            for t in result.tags:
                if t.epc in truth:
                    stats[p][0].append(
                        abs(float(sweep.along_m(t.position_m) - sweep.along_m(np.asarray(truth[t.epc]))))
                    )
                    stats[p][1].append(depth(t.position_m) - depth(truth[t.epc]))
    print(f"adarf-d1: {n_total} tags, params {plugin_params}")
    for p in plugins:
        a, d = np.array(stats[p][0]) * 100, np.abs(np.array(stats[p][1])) * 100
        if a.size == 0:
            print(f"  {p}: located 0/{n_total}")
            continue
        print(
            f"  {p}: located {a.size}/{n_total}, along-track median {np.median(a):.1f} cm (P90 "
            f"{np.percentile(a, 90):.1f}), depth median {np.median(d):.1f} cm (P90 {np.percentile(d, 90):.1f})"
        )


def main(argv: list[str]) -> None:
    opts = dict(a.split("=", 1) for a in argv if "=" in a)
    pos = [a for a in argv if "=" not in a]
    plugin_params = {k[2:]: _value(v) for k, v in opts.items() if k.startswith("p_")}
    plugins = opts.get("plugins", "shelfml").split(",")
    if pos[0] == "sim":
        sim_bench(pos[1], _seeds(pos[2]), opts, plugin_params, plugins)
    else:
        if len(pos) < 2:
            sys.exit(
                "adarf needs the data directory (AdaRF data set 1: one folder per pass with pass.csv.gz, truth.json)"
            )
        adarf_bench(Path(pos[1]), plugin_params, plugins)


if __name__ == "__main__":
    main(sys.argv[1:])
