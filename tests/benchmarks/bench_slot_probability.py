"""How honest the per-pass slot probabilities are, and what the slot decision makes of one pass.

Two sources of estimates, each localized with the installed plugins exactly as the service would
(``localize_pass_data``, no database):

- the ``aisle`` simulator preset (its own slots; truth.json says which slot each item is in and
  which items are misplaced), plugin ``auto``;
- the real AdaRF passes (the folder ``SHELFSCAN_ADARF_DIR`` names; skipped without it): three
  tags in front of one antenna track, scored on a virtual grid of slots in the plane the track can
  resolve (along the track x depth from it; unbounded in height), at several
  grid phases, since the real layout has a single slot. Plugin ``mrl``.

For every item estimate with a true slot, the per-pass probabilities are the plugin's where it
gives them, else the core's (``inventory.slot_evidence.derive_pass_probabilities``), and scored:
P(true slot), its log loss and Brier score, the share of "confidently wrong" estimates (P(true
slot) < 0.05) and a reliability table of the most probable slot (predicted P against how often it
is the true one). On the simulator the one-pass slot decision (``decide_slot``, default prior and
thresholds) is also tabulated against truth. Seeds 1-20 are for development, 21-40 held out.

Usage::

    .venv/bin/python tests/benchmarks/bench_slot_probability.py --seeds 1-5
    .venv/bin/python tests/benchmarks/bench_slot_probability.py --seeds 21-40 --label held-out --write

``--write`` stores the tables in docs/slot-decision.md (blocks ``slot-probability-<label>``).
Progress goes to stderr, the tables to stdout.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _report import replace_block
from _seeds import parse_seeds
from accuracy_data import adarf_passes
from shelfscan.config import Settings
from shelfscan.inventory.error_model import IDENTITY, ErrorModel, fit_error_model
from shelfscan.inventory.slot_evidence import PassEvidence, SiteSlots, decide_slot, derive_pass_probabilities
from shelfscan.localize.prepare import build_pass_data
from shelfscan.localize.registry import installed
from shelfscan.localize.runner import localize_pass_data
from shelfscan.sim import simulate

BINS = np.array([0.0, 0.5, 0.8, 0.95, 0.99, 1.0 + 1e-9])
#: AdaRF virtual slots: along the track x depth from it (m); a small shelf bin
GRID_M = (0.25, 0.30)
GRID_PHASES = 16


def progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


@dataclass
class Scores:
    p_true: list[float] = field(default_factory=list)
    p_top: list[float] = field(default_factory=list)
    top_is_true: list[bool] = field(default_factory=list)
    sources: Counter = field(default_factory=Counter)
    #: (truly misplaced, status) of the one-pass decision
    decisions: Counter = field(default_factory=Counter)
    #: (seed, plugin, the pass's fitted error model)
    models: list = field(default_factory=list)

    def add(self, probabilities: dict[str, float], p_none: float, true_slot: str) -> None:
        p = float(probabilities.get(true_slot, 0.0))
        top_slot, top_p = max(probabilities.items(), key=lambda sp: sp[1], default=(None, 0.0))
        if p_none > top_p:
            top_slot, top_p = None, p_none
        self.p_true.append(p)
        self.p_top.append(float(top_p))
        self.top_is_true.append(top_slot == true_slot)


def site_of(slots: list[dict]) -> SiteSlots:
    return SiteSlots.build(
        list(range(len(slots))),
        [s["slot_id"] for s in slots],
        np.array([s["min_m"] for s in slots], dtype=float),
        np.array([s["max_m"] for s in slots], dtype=float),
    )


def per_pass(  # type: ignore[no-untyped-def]
    site: SiteSlots, item, assigned: int | None, model: ErrorModel = IDENTITY
) -> tuple[dict[str, float], float, str]:
    if item.slot_probabilities is not None:
        given = {str(k): float(v) for k, v in item.slot_probabilities.items()}
        return given, max(0.0, 1.0 - sum(given.values())), "plugin"
    probabilities, p_none = derive_pass_probabilities(
        site, np.asarray(item.position_m, float), np.asarray(item.sigma_m, float), assigned, model
    )
    return probabilities, p_none, "core"


def pass_model(site: SiteSlots, items, assigned_of: dict, index: dict) -> ErrorModel:  # type: ignore[no-untyped-def]
    """The run's error model as the service fits it (``inventory.pass_error_models``): on the
    items whose probabilities the core derives, against their assigned slots."""
    rows = [
        (it, index[assigned_of[it.item_id]])
        for it in items
        if it.slot_probabilities is None and index.get(assigned_of.get(it.item_id)) is not None
    ]
    if not rows:
        return IDENTITY
    slot = np.array([k for _, k in rows])
    return fit_error_model(
        np.array([it.position_m for it, _ in rows], float),
        np.array([it.sigma_m for it, _ in rows], float),
        site.min_m[slot],
        site.max_m[slot],
    )


def bench_aisle(seeds: list[int], settings: Settings, error_models: bool = True) -> Scores:
    scores = Scores()
    registry = installed()
    for i, seed in enumerate(seeds):
        progress(f"bench_slot_probability: aisle seed {seed} ({i + 1}/{len(seeds)})")
        sim = simulate("aisle", seed)
        data = build_pass_data(sim.pass_id, sim.reads, sim.layout)
        outcome = localize_pass_data(data, "auto", registry=registry)
        site = site_of(sim.layout["slots"])
        index = {s: k for k, s in enumerate(site.slot_id)}
        assigned_of = {it["item_id"]: it.get("slot_id") for it in sim.layout["items"]}
        misplaced = set(sim.truth["misplaced"])
        for run in outcome.runs:
            model = pass_model(site, run.result.items, assigned_of, index) if error_models else IDENTITY
            scores.models.append((seed, run.plugin.name, model))
            for item in run.result.items:
                true_slot = sim.truth["items"].get(item.item_id, {}).get("slot_id")
                if true_slot is None:
                    continue
                assigned = index.get(assigned_of.get(item.item_id))
                probabilities, p_none, source = per_pass(site, item, assigned, model)
                scores.add(probabilities, p_none, true_slot)
                scores.sources[source] += 1
                evidence = PassEvidence(
                    np.asarray(item.position_m, float),
                    np.asarray(item.sigma_m, float),
                    probabilities if source == "plugin" else None,
                    p_none if source == "plugin" else None,
                    model,
                )
                decision = decide_slot(
                    site,
                    assigned,
                    [evidence],
                    epsilon=settings.misplaced_prior,
                    misplaced_below=settings.misplaced_below_p,
                    in_place_above=settings.in_place_above_p,
                    error_correlation=settings.fusion_error_correlation,
                )
                scores.decisions[(item.item_id in misplaced, decision.status)] += 1
    return scores


def virtual_grid(phase_m: np.ndarray) -> list[dict]:
    """Slots of ``GRID_M`` in x and y over the AdaRF working area, shifted by ``phase_m``; unbounded in z."""
    wx, wy = GRID_M
    out = []
    for i, x0 in enumerate(np.arange(-0.5, 1.5, wx) + phase_m[0]):
        for j, y0 in enumerate(np.arange(0.0, 1.8, wy) + phase_m[1]):
            out.append(
                {"slot_id": f"G{i:02d}-{j:02d}", "min_m": [x0, y0, -50.0], "max_m": [x0 + wx, y0 + wy, 50.0]}
            )
    return out


def bench_adarf(root: Path | None) -> tuple[Scores, int] | None:
    passes = list(adarf_passes(root)) if root is not None else []
    if not passes:
        progress(f"bench_slot_probability: no AdaRF passes (SHELFSCAN_ADARF_DIR={root}), AdaRF skipped")
        return None
    scores = Scores()
    registry = installed()
    rng = np.random.default_rng(0)
    phases = rng.uniform(0.0, 1.0, (GRID_PHASES, 2)) * np.array(GRID_M)
    for rp in passes:
        progress(f"bench_slot_probability: adarf {rp.name}")
        data = build_pass_data(rp.truth.get("pass_id", rp.name), rp.reads, rp.layout)
        outcome = localize_pass_data(data, "mrl", registry=registry)
        items = [i for run in outcome.runs for i in run.result.items]
        for phase in phases:
            grid = virtual_grid(phase)
            site = site_of(grid)
            for item in items:
                truth = np.asarray(rp.truth["items"][item.item_id]["position_m"], float)
                inside = [
                    s["slot_id"] for s in grid if np.all(truth >= s["min_m"]) and np.all(truth <= s["max_m"])
                ]
                if not inside:
                    continue
                probabilities, p_none, source = per_pass(site, _no_plugin(item), None)
                scores.add(probabilities, p_none, inside[0])
                scores.sources[source] += 1
    return scores, len(passes)


def _no_plugin(item):  # type: ignore[no-untyped-def]
    """The real layout's single slot means nothing on the virtual grid: score the core's derivation."""
    from dataclasses import replace

    return replace(item, slot_probabilities=None)


def summary_table(name: str, s: Scores) -> list[str]:
    p = np.array(s.p_true)
    if p.size == 0:
        return [f"| {name} | 0 | - | - | - | - | - |"]
    log_loss = float(np.mean(-np.log(np.maximum(p, 1e-12))))
    brier = float(np.mean((1 - p) ** 2))
    wrong = float(np.mean(p < 0.05))
    sources = ", ".join(f"{k} {v}" for k, v in sorted(s.sources.items()))
    return [
        f"| {name} | {p.size} ({sources}) | {np.median(p):.3f} | {log_loss:.3f} | {brier:.3f} | {wrong:.1%} "
        f"| {np.mean(s.top_is_true):.1%} |"
    ]


def reliability(s: Scores) -> list[str]:
    top, hit = np.array(s.p_top), np.array(s.top_is_true)
    lines = ["| P(most probable slot) | estimates | mean predicted | truly that slot |", "|---|---|---|---|"]
    idx = np.clip(np.digitize(top, BINS[1:-1]), 0, len(BINS) - 2)
    for b in range(len(BINS) - 1):
        sel = idx == b
        n = int(sel.sum())
        hi = min(BINS[b + 1], 1.0)
        if n:
            lines.append(f"| {BINS[b]:.2f}-{hi:.2f} | {n} | {top[sel].mean():.3f} | {hit[sel].mean():.3f} |")
        else:
            lines.append(f"| {BINS[b]:.2f}-{hi:.2f} | 0 | - | - |")
    return lines


def decision_table(s: Scores) -> list[str]:
    lines = ["| truth | in_place | uncertain | misplaced |", "|---|---|---|---|"]
    for truly, label in ((False, "in its slot"), (True, "misplaced")):
        row = [s.decisions[(truly, status)] for status in ("in_place", "uncertain", "misplaced")]
        lines.append(f"| {label} | " + " | ".join(str(v) for v in row) + " |")
    return lines


def models_table(s: Scores) -> list[str]:
    """The error models the aisle passes got (``inventory.error_model``), per plugin."""
    if not s.models:
        return []
    out = [
        "Error models fitted on the aisle passes (per pass and plugin: sigma scale s, share of lost "
        "estimates eps, their spread t; identity where not fitted):",
        "",
        "| plugin | passes | s median (range) | eps median (range) | t median x / y / z (m) | items per fit |",
        "|---|---|---|---|---|---|",
    ]
    for plugin in sorted({p for _, p, _ in s.models}):
        ms = [m for _, p, m in s.models if p == plugin]
        sc = np.array([m.sigma_scale for m in ms])
        ep = np.array([m.p_outlier for m in ms])
        ts = np.array([m.outlier_sigma_m for m in ms if m.p_outlier > 0]).reshape(-1, 3)
        n = np.array([m.n_items for m in ms])
        out.append(
            f"| {plugin} | {len(ms)} | {np.median(sc):.2f} ({sc.min():.2f}-{sc.max():.2f}) | "
            f"{np.median(ep):.2f} ({ep.min():.2f}-{ep.max():.2f}) | "
            + (" / ".join(f"{v:.2f}" for v in np.median(ts, axis=0)) if ts.size else "-")
            + f" | {int(np.median(n))} |"
        )
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", default="1-5", help="aisle seeds, e.g. 1-20 or 21-40")
    parser.add_argument("--label", default=None, help="docs block label (default: the seed range)")
    parser.add_argument("--no-adarf", action="store_true", help="skip the real AdaRF passes")
    parser.add_argument("--write", action="store_true", help="store the tables in docs/slot-decision.md")
    parser.add_argument(
        "--no-error-model",
        action="store_true",
        help="score the plugins' sigmas as they are, without the pass's fitted error model",
    )
    args = parser.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    settings = Settings()
    started = time.perf_counter()
    aisle = bench_aisle(seeds, settings, error_models=not args.no_error_model)
    adarf_dir = os.environ.get("SHELFSCAN_ADARF_DIR")
    adarf = None if args.no_adarf else bench_adarf(Path(adarf_dir) if adarf_dir else None)
    argv_text = " ".join(sys.argv[1:] if argv is None else argv)
    lines = [
        f"Command: `.venv/bin/python tests/benchmarks/bench_slot_probability.py {argv_text}`"
        f" ({(time.perf_counter() - started) / 60:.1f} min)",
        "",
        f"Per-pass slot probabilities: `aisle` seeds {seeds[0]}-{seeds[-1]} (plugin `auto`, the preset's slots)"
        + (
            f"; AdaRF, {adarf[1]} real passes (plugin `mrl`), on a virtual {GRID_M[0]:.2f} m x {GRID_M[1]:.2f} m"
            f" slot grid at {GRID_PHASES} phases"
            if adarf
            else "; AdaRF not run"
        )
        + ". P(true slot): the probability the pass gives the slot the item truly stands in.",
        "",
        "| source | estimates | median P(true slot) | log loss | Brier | P(true slot) < 0.05 | most probable = true |",
        "|---|---|---|---|---|---|---|",
        *summary_table("aisle", aisle),
        *(summary_table("AdaRF (virtual grid)", adarf[0]) if adarf else []),
        "",
        "Reliability, aisle: the most probable slot's predicted P against how often it is the true slot.",
        "",
        *reliability(aisle),
    ]
    if adarf:
        lines += ["", "Reliability, AdaRF (virtual grid):", "", *reliability(adarf[0])]
    lines += [
        "",
        f"One-pass slot decision on the aisle (prior {settings.misplaced_prior}, thresholds "
        f"{settings.misplaced_below_p} / {settings.in_place_above_p}), item estimates by truth:",
        "",
        *decision_table(aisle),
        "",
        *models_table(aisle),
    ]
    body = "\n".join(lines)
    print(body)
    if args.write:
        label = args.label or f"{seeds[0]}-{seeds[-1]}"
        replace_block("slot-decision.md", f"slot-probability-{label}", body)


if __name__ == "__main__":
    main()
