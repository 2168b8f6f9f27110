"""Does ``shelfscan plan`` predict the errors a pass reaches? Predicted vs achieved sigma per slot.

    .venv/bin/python tests/benchmarks/bench_planning.py [--preset aisle] [--seeds 21-40]
        [--set KEY=VALUE ...] [--efficiency FACTOR] [--block NAME] [--no-write] [--save FILE]

For each seed: simulate the preset, localize with ``auto`` as the service does
(``planning_runs.auto_tag_errors``), and give every located tag to the slot its item truly stands
in (truth.json). Per slot, the achieved error per map axis is the RMS of those tags' errors pooled
over the seeds; the prediction is ``shelfscan.planning.service.plan_site`` on that seed's layout
and the preset's own rig (:func:`rig_document`: its antennas, reader, frequency plan, speed and
the straight legs of its route), pooled the same way (the RMS of the per-seed sigmas). A slot is
*within* on an axis when achieved / predicted lies in [1/1.5, 1.5]. The table goes to the block
``--block`` of docs/planning.md under the command that made it. Not collected by pytest.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import replace_block
from _seeds import parse_seeds
from planning_runs import auto_tag_errors
from shelfscan.localize.registry import installed
from shelfscan.planning.efficiency import stored
from shelfscan.planning.rig import parse_rig
from shelfscan.planning.service import plan_site
from shelfscan.sim import preset_config
from shelfscan.sim.config import parse_override
from shelfscan.sim.presets import get_preset
from shelfscan.sim.presets.shelving import AISLE_PITCH_M
from shelfscan.sites.layout import parse_layout

ROOT = Path(__file__).resolve().parents[2]
FACTOR = 1.5
TARGET_SHARE = 0.80


def progress(message: str) -> None:
    print(f"[bench_planning {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def rig_document(preset: str, overrides: dict) -> dict:
    """The rig.json of a shelving preset (``aisle``, ``warehouse``): what the simulator drives.

    The route's straight drives along the aisles (``x``) are the legs, each given the aisle whose
    centre line it follows; the transfers between aisles (along ``y``) pass no slot and are left out.
    """
    config = preset_config(preset, **overrides)
    scene = get_preset(preset).build(config, np.random.default_rng([0, 1]), 0)
    legs = []
    for (_t0, _t1, kind, on), s0, s1 in zip(
        scene.route.segments, scene.route.state[:-1], scene.route.state[1:]
    ):
        if kind != "horizontal" or not on or abs(s1[1] - s0[1]) > 1e-6:
            continue
        aisle = int(round(s0[1] / AISLE_PITCH_M))
        legs.append({"start_m": [s0[0], s0[1]], "end_m": [s1[0], s1[1]], "aisle_id": f"A{aisle + 1:02d}"})
    return {
        "rig_id": f"sim-{preset}",
        "antennas": [
            {
                "port": m.port,
                "offset_m": list(m.offset_m),
                "boresight": list(m.boresight),
                "gain_dbi": config.antenna_gain_dbi,
                "beamwidth_deg": config.beamwidth_deg,
                "front_to_back_db": config.front_to_back_db,
            }
            for m in scene.rig.mounts
        ],
        "reader": {
            "read_rate_hz": config.read_rate_hz,
            "antenna_dwell_s": config.antenna_dwell_s,
            "tx_power_dbm": config.tx_power_dbm,
            "cable_loss_db": config.cable_loss_db,
            "reader_sensitivity_dbm": config.reader_sensitivity_dbm,
            "backscatter_loss_db": config.backscatter_loss_db,
            "noise_rad": config.noise_rad,
            "noise_knee_dbm": config.noise_knee_dbm,
            "pi_ambiguity": config.pi_ambiguity,
        },
        "frequency_plan": {
            "plan": config.frequency_plan,
            "channel_dwell_s": config.channel_dwell_s,
            "fixed_frequency_hz": config.fixed_frequency_hz,
        },
        "tags": {"sensitivity_dbm": config.tag_sensitivity_dbm},
        "robot": {"speed_m_s": config.speed_m_s},
        "route": legs,
    }


def tag_slots(sim_layout: dict, truth: dict) -> dict[str, str]:
    """EPC -> the slot its item truly stands in."""
    out = {}
    for item in sim_layout["items"]:
        slot = truth["items"][item["item_id"]]["slot_id"]
        for tag in item["tags"]:
            out[str(tag["epc"]).upper()] = slot
    return out


def compare(
    achieved_sq: dict[str, list[np.ndarray]],
    predicted_sq: dict[str, list[np.ndarray]],
    slot_ids: Sequence[str],
) -> dict:
    """Per slot achieved and predicted sigma (pooled RMS) and their ratio per axis."""
    rows = []
    for s in slot_ids:
        if s not in achieved_sq or s not in predicted_sq:
            continue
        a = np.sqrt(np.mean(np.concatenate(achieved_sq[s]), axis=0))
        p = np.sqrt(np.mean(np.array(predicted_sq[s]), axis=0))
        n = sum(x.shape[0] for x in achieved_sq[s])
        rows.append((s, a, p, n))
    return {"rows": rows}


def summary_table(rows: list, eta: float, label: str) -> str:
    """The headline: share of slots within the factor, per axis and on all three axes."""
    if not rows:
        return "no slot had a located tag"
    ratio = np.array([a / p for _, a, p, _ in rows])
    within = (ratio >= 1.0 / FACTOR) & (ratio <= FACTOR)
    all3 = within.all(axis=1)
    med = np.median(ratio, axis=0)
    lines = [
        "| slots compared | within 1.5x on x / y / z | within 1.5x on all three axes | median achieved / predicted x / y / z | target (>= 80 % of slots) |",
        "|---|---|---|---|---|",
        f"| {len(rows)} | {' / '.join(f'{100 * v:.0f} %' for v in within.mean(axis=0))} | {100 * all3.mean():.0f} % "
        f"| {' / '.join(f'{v:.2f}' for v in med)} | {'met' if all3.mean() >= TARGET_SHARE else 'not met'} |",
    ]
    return "\n".join(lines) + f"\n\nEfficiency factor {eta:.3g} ({label})."


def shares_within(rows: list, scale: float) -> tuple[np.ndarray, float]:
    """Per-axis and all-axes share of slots within ``FACTOR`` with every prediction times ``scale``."""
    ratio = np.array([a / (scale * p) for _, a, p, _ in rows])
    within = (ratio >= 1.0 / FACTOR) & (ratio <= FACTOR)
    return within.mean(axis=0), float(within.all(axis=1).mean())


def sensitivity_table(rows: list, eta: float, others: dict[str, float]) -> str:
    """The same comparison under other efficiency factors (predictions rescaled), and the best any
    single factor could do on these slots: how much of a miss is the factor, how much the bound's shape.
    The best factor is found on the checked slots themselves, so it is a diagnosis, never a plan's factor."""
    lines = [
        "| efficiency factor | within 1.5x on x / y / z | on all three axes |",
        "|---|---|---|",
    ]
    for name, value in others.items():
        axes, all3 = shares_within(rows, value / eta)
        lines.append(
            f"| {name}: {value:.3g} | {' / '.join(f'{100 * v:.0f} %' for v in axes)} | {100 * all3:.0f} % |"
        )
    grid = np.geomspace(0.05, 2000.0, 400)
    best = max(grid, key=lambda g: shares_within(rows, g / eta)[1])
    axes, all3 = shares_within(rows, best / eta)
    lines.append(
        f"| best single factor on these slots (diagnosis only): {best:.3g} "
        f"| {' / '.join(f'{100 * v:.0f} %' for v in axes)} | {100 * all3:.0f} % |"
    )
    return "\n".join(lines)


def stored_factors() -> dict[str, float]:
    """Every factor efficiency.json holds: each measurement pooled and per plugin."""
    data = stored()
    out = {}
    for label, m in data["measurements"].items():
        out[f"{label}, all of auto's tags"] = float(m["factor"])
        for plugin, v in m.get("per_plugin", {}).items():
            out[f"{label}, {plugin}"] = float(v["eta"])
    return out


def slot_table(rows: list) -> str:
    lines = [
        "| slot | tags (pooled) | achieved x / y / z (cm) | predicted x / y / z (cm) | achieved / predicted |",
        "|---|---|---|---|---|",
    ]
    for s, a, p, n in rows:
        lines.append(
            f"| {s} | {n} | {' / '.join(f'{100 * v:.1f}' for v in a)} | "
            f"{' / '.join('-' if not np.isfinite(v) else f'{100 * v:.1f}' for v in p)} | "
            f"{' / '.join(f'{v:.2f}' for v in a / p)} |"
        )
    return "\n".join(lines)


def run_passes(
    args: argparse.Namespace, overrides: dict, seeds: list[int], command: str
) -> tuple[list, float, str, str, list, dict]:
    rig = parse_rig(rig_document(args.preset, overrides))
    registry = installed()
    achieved_sq: dict[str, list[np.ndarray]] = {}
    predicted_sq: dict[str, list[np.ndarray]] = {}
    realized_sq: dict[str, list[np.ndarray]] = {}
    bound_sq: dict[str, list[np.ndarray]] = {}
    slot_ids: list[str] = []
    started = time.perf_counter()
    cpu = time.process_time()
    eff_label, eta = "", float("nan")
    for seed in seeds:
        run = auto_tag_errors(args.preset, seed, registry, overrides)
        plan = plan_site(parse_layout(run.layout), rig, args.efficiency)
        eff_label, eta = str(plan.efficiency.source.get("label")), plan.efficiency.factor
        if plan.efficiency.source.get("plugin"):
            eff_label += f", {plan.efficiency.source['plugin']}"
        slot_ids = [s.slot_id for s in plan.slots]
        for s in plan.slots:
            predicted_sq.setdefault(s.slot_id, []).append(np.square(np.asarray(s.sigma_m)))
            bound_sq.setdefault(s.slot_id, []).append(np.square(np.asarray(s.bound_m)))
        where = tag_slots(run.layout, run.truth)
        for epc, err, bound in zip(run.epcs, run.error_m, run.bound_m, strict=True):
            if epc in where:  # reference tags belong to no slot
                achieved_sq.setdefault(where[epc], []).append(np.square(err)[None, :])
                if np.all(np.isfinite(bound)):
                    realized_sq.setdefault(where[epc], []).append(np.square(bound)[None, :])
        progress(f"{args.preset} seed {seed}: {len(run.epcs)}/{run.tags_read} tags located")
    rows = compare(achieved_sq, predicted_sq, slot_ids)["rows"]
    bound_rows = compare(realized_sq, bound_sq, slot_ids)["rows"]
    medians = {s: np.median(np.sqrt(np.concatenate(v)), axis=0) for s, v in realized_sq.items()}
    minutes = (time.perf_counter() - started) / 60
    cpu_min = (time.process_time() - cpu) / 60
    head = f"Command: `.venv/bin/{command}` ({minutes:.1f} min wall, {cpu_min:.1f} min CPU, measured under load)\n\n"
    return rows, eta, eff_label, head, bound_rows, medians


def bound_table(rows: list, medians: dict[str, np.ndarray]) -> str:
    """The plan's expected bound against the bound of each pass's own reads (``pass_bound_m``),
    per slot over its located tags and the seeds: how well the plan knows the reads. RMS as the
    prediction is compared (heavy-tailed: a few tags in a fade carry it), and the median tag's."""
    if not rows:
        return "no bound to compare"
    axes, all3 = shares_within(rows, 1.0)
    med = np.median(np.array([a / p for _, a, p, _ in rows]), axis=0)
    line = [
        "| slots | per slot | bound of the reads / expected bound, median over slots x / y / z "
        "| within 1.5x on x / y / z | on all three axes |",
        "|---|---|---|---|---|",
        f"| {len(rows)} | RMS over the slot's tags | {' / '.join(f'{v:.2f}' for v in med)} "
        f"| {' / '.join(f'{100 * v:.0f} %' for v in axes)} | {100 * all3:.0f} % |",
    ]
    if medians:
        typical = [(s, medians[s], p, n) for s, _, p, n in rows if s in medians]
        axes, all3 = shares_within(typical, 1.0)
        med = np.median(np.array([a / p for _, a, p, _ in typical]), axis=0)
        line.append(
            f"| {len(typical)} | the slot's median tag (against the same RMS expected bound) | {' / '.join(f'{v:.2f}' for v in med)} "
            f"| {' / '.join(f'{100 * v:.0f} %' for v in axes)} | {100 * all3:.0f} % |"
        )
    return "\n".join(line)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="aisle", choices=("aisle", "warehouse"))
    parser.add_argument("--seeds", default="21-40", help="held-out seeds 21-40 by default")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--efficiency", type=float, default=None, help="instead of the stored factor")
    parser.add_argument("--block", default=None, help="docs/planning.md block (default: planning-<preset>)")
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--save", type=Path, default=None, help="also store the per-slot numbers as JSON")
    parser.add_argument(
        "--from-saved",
        type=Path,
        default=None,
        metavar="FILE",
        help="render the tables from a --save file instead of running the passes again",
    )
    args = parser.parse_args(argv)
    overrides = dict(parse_override(t) for t in args.overrides)
    seeds = parse_seeds(args.seeds)
    command = "python tests/benchmarks/bench_planning.py" + "".join(
        f" {shlex.quote(a)}" for a in (sys.argv[1:] if argv is None else argv)
    )
    if args.from_saved is not None:
        saved = json.loads(args.from_saved.read_text())
        rows = [
            (r["slot_id"], np.array(r["achieved_m"]), np.array(r["predicted_m"]), r["tags"])
            for r in saved["rows"]
        ]
        eta, eff_label, head = saved["eta"], saved["efficiency"], saved["head"]
        bound_rows = [
            (r["slot_id"], np.array(r["achieved_m"]), np.array(r["predicted_m"]), r["tags"])
            for r in saved.get("bound_rows", [])
        ]
        medians = {k: np.array(v) for k, v in saved.get("median_bound_m", {}).items()}
    else:
        rows, eta, eff_label, head, bound_rows, medians = run_passes(args, overrides, seeds, command)
    body = (
        head
        + summary_table(rows, eta, eff_label)
        + "\n\nThe same slots under every stored factor, and the best a single factor could do:\n\n"
        + sensitivity_table(rows, eta, stored_factors())
        + "\n\nThe plan's expected bound against the bound of the passes' own reads (the read model alone, "
        "no efficiency factor):\n\n" + bound_table(bound_rows, medians) + "\n\n" + slot_table(rows)
    )
    print(body)
    if args.save is not None:
        args.save.parent.mkdir(parents=True, exist_ok=True)
        args.save.write_text(
            json.dumps(
                {
                    "command": command,
                    "head": head,
                    "eta": eta,
                    "efficiency": eff_label,
                    "rows": [
                        {"slot_id": s, "achieved_m": a.tolist(), "predicted_m": p.tolist(), "tags": n}
                        for s, a, p, n in rows
                    ],
                    "median_bound_m": {k: v.tolist() for k, v in medians.items()},
                    "bound_rows": [
                        {"slot_id": s, "achieved_m": a.tolist(), "predicted_m": p.tolist(), "tags": n}
                        for s, a, p, n in bound_rows
                    ],
                }
            )
        )
    if not args.no_write:
        block = args.block or f"planning-{args.preset}"
        replace_block("planning.md", block, body)
        progress(f"wrote block {block} of docs/planning.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
