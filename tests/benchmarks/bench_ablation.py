"""What holds the aisle's accuracy back: the reader offsets' source and each physical effect, one at a time.

    .venv/bin/python tests/benchmarks/bench_ablation.py [--seeds 1,2] [--held-out 21,22]
        [--every 10] [--no-write]

For each variant and seed it simulates an ``aisle`` pass (``shelfscan.sim.simulate`` with the
variant's overrides), builds the plugin input as the service does
(``shelfscan.localize.prepare.build_pass_data``, layout slots, surfaces and reference tags
included) and measures three things:

- the core's pass calibration (``shelfscan.localize.calibration.calibrate``: reference tags, else
  self-calibration) against the simulator's true reader offsets, gauge-free, as
  bench_calibration.py scores it;
- the hologram (what ``auto`` runs on a hopping aisle) on every tag of the pass; it keeps one
  unknown offset per channel and uses no calibration, so the offset rows leave it unchanged;
- shelfml (our coherent localizer: offsets, surfaces, slot prior) on every ``--every``-th tag,
  given the variant's offsets: from the simulator's truth, from the core's calibration
  (reference tags), from self-calibration (reference tags left out of the calibration), or none.

Effects are switched off through the simulator's own switches (docs/simulator.md): multipath
(``multipath``), polarisation (``polarization``), odometry (``odometry_error``: the reported pose's
drift and noise), motion (``motion_error``: the true path's wobble and speed jitter), the pi
ambiguity (``pi_ambiguity``). Seeds of ``--seeds`` are development seeds, those of ``--held-out``
are reported apart. Not collected by pytest; the table goes to the ``ablation`` block of
docs/accuracy.md, progress to stderr.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import replace_block
from _seeds import parse_seeds
from bench_calibration import gauge_free_errors
from shelfscan.localize.calibration import calibrate, known_offsets
from shelfscan.localize.prepare import build_pass_data
from shelfscan.localize.registry import installed
from shelfscan.sim import simulate

PRESET = "aisle"


ALL_OFF = dict.fromkeys(
    ("multipath", "polarization", "odometry_error", "motion_error", "pi_ambiguity"), False
)


@dataclass(frozen=True)
class Variant:
    label: str
    overrides: dict = field(default_factory=dict)
    #: where shelfml's offsets come from: truth, core, self or none
    offsets: str = "core"

    @property
    def runs_hologram(self) -> bool:
        """The hologram uses no offsets: on the shipped reads it would repeat the first row."""
        return bool(self.overrides) or self.offsets == "core"


VARIANTS = (
    Variant("as shipped (offsets: the core's calibration from reference tags)"),
    Variant("offsets from the simulator's truth", offsets="truth"),
    Variant("offsets from self-calibration (reference tags left out)", offsets="self"),
    Variant("offsets unknown (no calibration)", offsets="none"),
    Variant("multipath off", {"multipath": False}),
    Variant("polarisation off", {"polarization": False}),
    Variant("odometry error off", {"odometry_error": False}),
    Variant("motion error off", {"motion_error": False}),
    Variant("pi ambiguity off", {"pi_ambiguity": False}),
    Variant("all five off", ALL_OFF),
)


@dataclass
class Tally:
    cal_err_rad: list = field(default_factory=list)
    holo_err_m: list = field(default_factory=list)
    sml_err_m: list = field(default_factory=list)
    sml_slot_ok: list = field(default_factory=list)
    sml_false_flags: int = 0
    sml_true_flags: int = 0
    sml_misplaced: int = 0
    sml_items: int = 0
    holo_cpu_s: float = 0.0
    sml_cpu_s: float = 0.0
    holo_reads: int = 0
    sml_reads: int = 0
    passes: int = 0


def true_offsets(truth: dict):  # type: ignore[no-untyped-def]
    reader = truth["reader"]
    by_port = {int(p): np.asarray(v, float) for p, v in reader["phase_offset_rad"].items()}
    return known_offsets(np.asarray(reader["channels_hz"], float), by_port), by_port


def offsets_for(variant: Variant, sim, full_data, truth_cal):  # type: ignore[no-untyped-def]
    if variant.offsets == "truth":
        return truth_cal
    if variant.offsets == "none":
        return None
    if variant.offsets == "self":
        bare = {k: v for k, v in sim.layout.items() if k != "reference_tags"}
        return calibrate(build_pass_data(sim.pass_id, sim.reads, bare))
    return calibrate(full_data)


def located(name: str, data, true_tags: dict, refs: set[str]):  # type: ignore[no-untyped-def]
    """Plugin ``name`` on ``data``: its result, the located tags' errors (reference tags aside), its
    CPU seconds and the reads it was given."""
    plugin = installed().get(name)
    start = time.process_time()
    result = plugin.cls().localize(data, plugin.cls.Params())
    cpu_s = time.process_time() - start
    errors = [
        np.asarray(t.position_m) - np.asarray(true_tags[t.epc])
        for t in result.tags
        if t.epc in true_tags and t.epc not in refs
    ]
    return result, errors, cpu_s, sum(g.n for g in data.groups if g.epc not in refs)


def one_pass(variant: Variant, seed: int, every: int, tally: Tally) -> None:
    sim = simulate(PRESET, seed, **variant.overrides)
    truth = sim.truth
    truth_cal, by_port = true_offsets(truth)
    full = build_pass_data(sim.pass_id, sim.reads, sim.layout)
    given = offsets_for(variant, sim, full, truth_cal)
    if given is not None:
        hz = np.asarray(truth["reader"]["channels_hz"], float)
        tally.cal_err_rad.append(gauge_free_errors(given, sorted(by_port), hz, by_port))
    refs = {r.epc for r in full.reference_tags}
    targets = sorted(set(truth["tags"]) - refs)
    if variant.runs_hologram:
        _, errors, cpu, reads = located("hologram", full, truth["tags"], refs)
        tally.holo_err_m += errors
        tally.holo_cpu_s += cpu
        tally.holo_reads += reads
    subset = build_pass_data(sim.pass_id, sim.reads, sim.layout, epcs=targets[::every])
    subset = replace(subset, calibration=given)
    shelfml, errors, cpu, reads = located("shelfml", subset, truth["tags"], refs)
    tally.sml_err_m += errors
    tally.sml_cpu_s += cpu
    tally.sml_reads += reads
    for item in shelfml.items:
        probs = item.slot_probabilities
        if not probs or item.item_id not in truth["items"]:
            continue
        true_slot = truth["items"][item.item_id]["slot_id"]
        assigned = subset.items[item.item_id].slot_id
        tally.sml_items += 1
        tally.sml_slot_ok.append(max(probs, key=probs.get) == true_slot)
        flagged = probs.get(assigned, 0.0) < 0.05
        tally.sml_misplaced += true_slot != assigned
        tally.sml_true_flags += flagged and true_slot != assigned
        tally.sml_false_flags += flagged and true_slot == assigned
    tally.passes += 1


def _norm_stats(errors: list) -> str:
    if not errors:
        return "as above"
    e = np.linalg.norm(np.asarray(errors), axis=1) * 100
    return f"{np.median(e):.1f} / {np.percentile(e, 90):.1f}"


def _axes(errors: list) -> str:
    if not errors:
        return "as above"
    med = np.median(np.abs(np.asarray(errors)), axis=0) * 100
    return " / ".join(f"{v:.1f}" for v in med)


def row(variant: Variant, seeds_label: str, t: Tally) -> str:
    cal = f"{np.median(np.concatenate(t.cal_err_rad)):.2f}" if t.cal_err_rad else "-"
    slot = f"{100 * np.mean(t.sml_slot_ok):.0f} % of {t.sml_items}" if t.sml_items else "-"
    return (
        f"| {variant.label} | {seeds_label} | {variant.offsets}: {cal} | {_norm_stats(t.holo_err_m)} "
        f"| {_axes(t.holo_err_m)} | {_norm_stats(t.sml_err_m)} | {_axes(t.sml_err_m)} "
        f"| {slot} | {t.sml_true_flags} of {t.sml_misplaced} / {t.sml_false_flags} "
        f"| {f'{t.holo_reads / t.holo_cpu_s:,.0f}' if t.holo_cpu_s else '-'} "
        f"/ {t.sml_reads / max(t.sml_cpu_s, 1e-9):,.0f} |"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="1,2", help="development seeds")
    parser.add_argument("--held-out", default="21,22", help="held-out seeds ('' for none)")
    parser.add_argument("--every", type=int, default=10, help="shelfml locates every N-th tag (it is slow)")
    parser.add_argument("--no-write", action="store_true", help="do not update docs/accuracy.md")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    ranges = {f"{args.seeds} (development)": parse_seeds(args.seeds)}
    if args.held_out:
        ranges[f"{args.held_out} (held out)"] = parse_seeds(args.held_out)
    lines = [
        "| variant | seeds | shelfml's offsets: source, median error (rad) | hologram 3D median / P90 (cm) "
        "| hologram median x / y / z (cm) | shelfml 3D median / P90 (cm) "
        "| shelfml median x / y / z (cm) | shelfml: most probable slot = true slot | shelfml flags (P(assigned) < 0.05): "
        "misplaced items flagged / items in place flagged | reads/s CPU, hologram / shelfml |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for variant in VARIANTS:
        for label, seeds in ranges.items():
            tally = Tally()
            for seed in seeds:
                print(f"ablation: {variant.label}, seed {seed}", file=sys.stderr, flush=True)
                one_pass(variant, seed, args.every, tally)
            lines.append(row(variant, label, tally))
            print(lines[-1], file=sys.stderr, flush=True)
    command = "tests/benchmarks/bench_ablation.py " + shlex.join(sys.argv[1:] if argv is None else argv)
    minutes = (time.perf_counter() - started) / 60
    body = (
        f"Command: `.venv/bin/python {command.strip()}` ({minutes:.0f} min on this machine)\n\n"
        f"`{PRESET}`; the hologram on every tag of each pass, shelfml on every {args.every}th. Offsets' "
        "error: shelfml's offsets (core: the core's calibration, reference tags; self: self-calibration; "
        "truth: the simulator's) against the true reader offsets per (port, channel), gauge-free and mod pi "
        "where the estimate is (bench_calibration.py); uniformly wrong offsets would give 0.79. Flags: items of "
        "shelfml's subset whose planned slot it gives a probability below 0.05 (the inventory's misplaced "
        "threshold, one pass, no fusion), split by whether the item is truly misplaced.\n\n"
        + "\n".join(lines)
    )
    print(body)
    if not args.no_write:
        replace_block("accuracy.md", "ablation", body)


if __name__ == "__main__":
    main()
