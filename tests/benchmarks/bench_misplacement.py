"""The morning report as a user gets it: simulate, import, ingest, localize, report, score.

Drives the ``shelfscan`` command line exactly as an operator would, one fresh SQLite database per
simulated pass (``layout import``, ``ingest``, ``localize --plugin auto``, ``report misplaced``,
``report uncertain`` where installed, ``tags`` and ``positions``), and scores what it printed
against the simulator's ``truth.json``. Results are pooled over the seeds of one range.

Scoring (the report's contract, formats.md section 4):

- a flag (a row of ``report misplaced``) is a hit when truth lists the item as misplaced, whatever
  slot the row names; the share of hits naming the true slot is reported beside it;
- a truly misplaced item reported *uncertain* counts as missed;
- "uncertain share" is the uncertain items over the items whose tags were read;
- per-tag 3D error and sigma honesty over the located tags (``shelfscan tags``), and the same for
  the items' current positions (``shelfscan positions``: fused over the passes kept, so after
  several ``--nights`` they show what fusion does to the sigma);
- the reliability table bins every read item by ``1 - P(assigned slot)`` (the misplacement
  confidence, from ``positions``' ``slot_probabilities`` where the service gives them) and shows
  the share truly misplaced in each bin.

Usage::

    .venv/bin/python tests/benchmarks/bench_misplacement.py --preset aisle --seeds 1-20
    .venv/bin/python tests/benchmarks/bench_misplacement.py --preset aisle --seeds 21-40 --label held-out
    .venv/bin/python tests/benchmarks/bench_misplacement.py --preset aisle --seeds 1-5 --drop surfaces

``--drop surfaces|reference_tags`` removes that field from the layout before import (ablation);
``--set KEY=VALUE`` passes simulator overrides; ``--write`` stores the table in docs/accuracy.md
(block ``misplacement-<preset>-<label>``). Progress goes to stderr, the table to stdout.
``--keep DIR`` keeps each pass's simulation and database (a rerun replaces them).
``--nights N`` reads each scene on N successive nights (the simulator's ``scene_seed``,
``reader_seed`` and ``start_day``: the same shelves and reader, each night's own motion and
reads) into one database, scores the report after each night and prints that beside the last
night's full table; night 1 is the plain pass of the seed.
With ``--set n_moved=K`` (and ``moved_from_day``) the simulator moves K more items to another
slot from that night on, and the by-night table counts how many of them each morning flags.
``--save-raw FILE`` stores every read item's confidence and truth as JSON (under ``build/``, not
committed) for ``accuracy_plots.py --reliability FILE``; ``--plots`` draws the reliability
diagram at the end of the run (into docs/img/accuracy/).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _report import replace_block
from _seeds import parse_seeds
from accuracy_plots import DEFAULT_OUT, RELIABILITY_BINS, plot_reliability, reliability_bins

SHELFSCAN = str(Path(sys.executable).with_name("shelfscan"))


def run(args: list[str], db: str, *, stdin: bytes | None = None) -> str:
    env = {**os.environ, "SHELFSCAN_DATABASE_URL": db}
    done = subprocess.run([SHELFSCAN, *args], env=env, capture_output=True, input=stdin, check=False)
    if done.returncode != 0:
        raise SystemExit(f"shelfscan {' '.join(args)} failed ({done.returncode}):\n{done.stderr.decode()}")
    return done.stdout.decode()


def has_command(*words: str) -> bool:
    done = subprocess.run([SHELFSCAN, *words, "--help"], capture_output=True, check=False)
    return done.returncode == 0


@dataclass
class Pooled:
    flagged: int = 0
    hits: int = 0
    hits_true_slot: int = 0
    misplaced_truth: int = 0
    found: int = 0
    uncertain: int = 0
    uncertain_misplaced: int = 0
    read_items: int = 0
    tags_truth: int = 0
    tags_located: int = 0
    err_xyz_m: list[np.ndarray] = field(default_factory=list)
    sigma_xyz_m: list[np.ndarray] = field(default_factory=list)
    #: the items' current (fused) positions against truth, and the sigma they report
    item_err_xyz_m: list[np.ndarray] = field(default_factory=list)
    item_sigma_xyz_m: list[np.ndarray] = field(default_factory=list)
    confidence: list[float] = field(default_factory=list)
    truly_misplaced: list[bool] = field(default_factory=list)
    localize_s: float = 0.0
    reads: int = 0
    #: items the simulator moved on a later night (``n_moved``): how many, flagged, uncertain
    moved: int = 0
    moved_flagged: int = 0
    moved_uncertain: int = 0


def score_pass(sim_dir: Path, db: str, pooled: Pooled, *, uncertain_cmd: bool, plugin: str) -> None:
    truth = json.loads((sim_dir / "truth.json").read_text())
    layout = json.loads((sim_dir / "layout.json").read_text())
    assigned = {it["item_id"]: it.get("slot_id") for it in layout["items"]}
    misplaced_truth = set(truth.get("misplaced", []))
    pooled.misplaced_truth += len(misplaced_truth)

    flags = json.loads(run(["report", "misplaced", "--format", "json"], db))
    flagged = {row["item_id"]: row for row in flags}
    uncertain: set[str] = set()
    if uncertain_cmd:
        uncertain = {
            row["item_id"] for row in json.loads(run(["report", "uncertain", "--format", "json"], db))
        }
    positions = json.loads(run(["positions", "--format", "json"], db))
    tags = json.loads(run(["tags", "--format", "json"], db))

    pooled.flagged += len(flagged)
    for item_id, row in flagged.items():
        if item_id in misplaced_truth:
            pooled.hits += 1
            true_slot = truth["items"][item_id]["slot_id"]
            named = row.get("most_probable_slot_id") or row.get("observed_slot_id")
            pooled.hits_true_slot += int(named == true_slot)
    pooled.found += len(misplaced_truth & set(flagged))
    pooled.uncertain += len(uncertain)
    pooled.uncertain_misplaced += len(uncertain & misplaced_truth)
    moved = {item_id for item_id, item in truth["items"].items() if "moved_on_day" in item}
    pooled.moved += len(moved)
    pooled.moved_flagged += len(moved & set(flagged))
    pooled.moved_uncertain += len(moved & uncertain)

    read_items = {p["item_id"] for p in positions}
    pooled.read_items += len(read_items)
    for p in positions:
        true_item = truth["items"].get(p["item_id"])
        if true_item is not None and p.get("sigma_m") is not None:
            pooled.item_err_xyz_m.append(np.asarray(p["position_m"]) - np.asarray(true_item["position_m"]))
            pooled.item_sigma_xyz_m.append(np.asarray(p["sigma_m"]))
    for p in positions:
        probs = p.get("slot_probabilities")
        if probs is None:
            continue
        p_assigned = float(probs.get(assigned.get(p["item_id"]) or "", 0.0))
        pooled.confidence.append(1.0 - p_assigned)
        pooled.truly_misplaced.append(p["item_id"] in misplaced_truth)

    truth_tags = truth["tags"]
    located = {t["epc"]: t for t in tags if t["epc"] in truth_tags}
    pooled.tags_truth += len(set(truth_tags) - {r["epc"] for r in layout.get("reference_tags", [])})
    pooled.tags_located += len(located)
    for epc, t in located.items():
        pooled.err_xyz_m.append(np.asarray(t["position_m"]) - np.asarray(truth_tags[epc]))
        pooled.sigma_xyz_m.append(np.asarray(t["sigma_m"]))


#: a later night's pass seed: the scene's seed plus this times (night - 1), clear of any seed range
NIGHT_SEED_STRIDE = 100_000


def night_settings(seed: int, night: int, nights: int) -> tuple[int, list[str]]:
    """The pass seed and simulator overrides of ``night`` (1-based) over the scene of ``seed``.

    One night is the plain pass of ``seed``. With more, every night shares the scene and the
    reader of ``seed`` (``scene_seed``, ``reader_seed``) and starts a day after the one before;
    night 1 is still, read for read, the plain pass of ``seed``.
    """
    if nights == 1:
        return seed, []
    pass_seed = seed + NIGHT_SEED_STRIDE * (night - 1)
    sets = [f"scene_seed={seed}", f"reader_seed={seed}", f"start_day={night - 1}"]
    return pass_seed, [a for kv in sets for a in ("--set", kv)]


def one_seed(
    preset: str, seed: int, work: Path, args: argparse.Namespace, pooled: list[Pooled], uncertain_cmd: bool
) -> None:
    """Every night of the scene of ``seed`` into one database, scored into ``pooled[night - 1]``
    after each night's localization: the report the operator reads that morning."""
    sets = [a for kv in args.set for a in ("--set", kv)]
    (work / f"{preset}-{seed}.db").unlink(missing_ok=True)
    db = f"sqlite:///{work / f'{preset}-{seed}.db'}"
    for night in range(1, len(pooled) + 1):
        pass_seed, night_sets = night_settings(seed, night, len(pooled))
        sim_dir = work / (f"{preset}-{seed}" if night == 1 else f"{preset}-{seed}-night-{night}")
        simulate = ["simulate", preset, "--seed", str(pass_seed), "--out", str(sim_dir), "--no-csv"]
        run([*simulate, *sets, *night_sets], "sqlite://")
        if night == 1:
            layout_path = sim_dir / "layout.json"
            if args.drop:
                layout = json.loads(layout_path.read_text())
                for key in args.drop:
                    layout.pop(key, None)
                layout_path = sim_dir / "layout-ablation.json"
                layout_path.write_text(json.dumps(layout))
            run(["layout", "import", str(layout_path)], db)
        ingested = json.loads(run(["ingest", str(sim_dir / "pass.mcap")], db))
        pooled[night - 1].reads += int(ingested["reads_stored"])
        started = time.perf_counter()
        run(["localize", ingested["pass_id"], "--plugin", args.plugin], db)
        pooled[night - 1].localize_s += time.perf_counter() - started
        score_pass(sim_dir, db, pooled[night - 1], uncertain_cmd=uncertain_cmd, plugin=args.plugin)


def _ratio(a: int, b: int) -> str:
    return f"{a / b:.2f}" if b else "-"


def headline(pooled: Pooled) -> dict[str, str]:
    """The figures another benchmark sets beside this one's (bench_night.py), as the table prints them."""
    err_cm = 100 * np.linalg.norm(np.array(pooled.err_xyz_m), axis=1) if pooled.err_xyz_m else np.zeros(0)
    return {
        "misplaced_truth": str(pooled.misplaced_truth),
        "flagged": str(pooled.flagged),
        "precision_recall": f"{_ratio(pooled.hits, pooled.flagged)} / {_ratio(pooled.found, pooled.misplaced_truth)}",
        "uncertain_share": _ratio(pooled.uncertain, pooled.read_items),
        "tags_located": f"{pooled.tags_located}/{pooled.tags_truth}",
        "err_cm": f"{np.median(err_cm):.1f} / {np.percentile(err_cm, 90):.1f}" if err_cm.size else "-",
    }


def items_within(pooled: Pooled, n_sigma: float) -> np.ndarray:
    """Per axis, the share of the items' current positions within ``n_sigma`` of truth."""
    err = np.abs(np.array(pooled.item_err_xyz_m))
    return np.mean(err / np.maximum(np.array(pooled.item_sigma_xyz_m), 1e-9) <= n_sigma, axis=0)


def table(pooled: Pooled, args: argparse.Namespace, seeds: list[int]) -> str:
    err = np.abs(np.array(pooled.err_xyz_m)) if pooled.err_xyz_m else np.zeros((0, 3))
    sig = np.array(pooled.sigma_xyz_m) if pooled.sigma_xyz_m else np.zeros((0, 3))
    norm_cm = 100 * np.linalg.norm(err, axis=1) if err.size else np.zeros(0)
    head = headline(pooled)
    lines = [
        f"Command: `.venv/bin/python tests/benchmarks/bench_misplacement.py {' '.join(args.argv)}`",
        "",
        f"{args.preset}, seeds {args.seeds} ({len(seeds)} passes, pooled), plugin `{args.plugin}`"
        + (
            f"; each scene read on {args.nights} successive nights, the report after the last"
            if args.nights > 1
            else ""
        )
        + (f", layout without {', '.join(args.drop)}" if args.drop else "")
        + (f", simulator overrides {' '.join(args.set)}" if args.set else "")
        + ".",
        "",
        "| what | value |",
        "|---|---|",
        f"| misplaced in truth | {pooled.misplaced_truth} |",
        f"| flagged misplaced | {pooled.flagged} |",
        f"| precision / recall | {head['precision_recall']} |",
        f"| flags naming the true slot | {_ratio(pooled.hits_true_slot, pooled.hits)} |",
        f"| uncertain (of read items) | {pooled.uncertain} of {pooled.read_items}"
        f" ({_ratio(pooled.uncertain, pooled.read_items)}); truly misplaced among them: {pooled.uncertain_misplaced} |",
        f"| tags located | {pooled.tags_located}/{pooled.tags_truth} |",
    ]
    if norm_cm.size:
        med = np.median(100 * err, axis=0)
        p90 = np.percentile(100 * err, 90, axis=0)
        z = err / np.maximum(sig, 1e-9)
        within2 = np.mean(z <= 2, axis=0)
        within3 = np.mean(z <= 3, axis=0)
        sharp = np.median(sig, axis=0) / np.maximum(np.median(err, axis=0), 1e-9)
        lines += [
            f"| per-tag 3D error median / P90 (cm) | {head['err_cm']} |",
            f"| per-axis median x / y / z (cm) | {med[0]:.1f} / {med[1]:.1f} / {med[2]:.1f} |",
            f"| per-axis P90 x / y / z (cm) | {p90[0]:.1f} / {p90[1]:.1f} / {p90[2]:.1f} |",
            "| within 2 sigma x / y / z | " + " / ".join(f"{v:.0%}" for v in within2) + " |",
            "| within 3 sigma x / y / z | " + " / ".join(f"{v:.0%}" for v in within3) + " |",
            "| median sigma / median abs error x / y / z | " + " / ".join(f"{v:.2f}" for v in sharp) + " |",
        ]
    if pooled.item_err_xyz_m:
        med = np.median(100 * np.abs(np.array(pooled.item_err_xyz_m)), axis=0)
        lines += [
            f"| items' positions (fused over the passes kept): median error x / y / z (cm) | {med[0]:.1f} / {med[1]:.1f} / {med[2]:.1f} |",
            "| items within 2 sigma x / y / z | "
            + " / ".join(f"{v:.0%}" for v in items_within(pooled, 2))
            + " |",
            "| items within 3 sigma x / y / z | "
            + " / ".join(f"{v:.0%}" for v in items_within(pooled, 3))
            + " |",
        ]
    rate = pooled.reads / pooled.localize_s if pooled.localize_s else 0.0
    lines.append(
        f"| localize wall time, whole CLI call (s) | {pooled.localize_s:.1f} ({rate:,.0f} reads/s incl. start-up) |"
    )
    if pooled.confidence:
        conf = np.array(pooled.confidence)
        truly = np.array(pooled.truly_misplaced)
        lines += [
            "",
            "Reliability of the misplacement confidence over all read items (1 - P(assigned slot)):",
            "",
            "| 1 - P(assigned) | items | truly misplaced | share |",
            "|---|---|---|---|",
        ]
        _, share, count = reliability_bins(conf, truly)
        bins = RELIABILITY_BINS
        for b, n in enumerate(count.tolist()):
            k = round(share[b] * n) if n else 0
            lines.append(f"| {bins[b]:.1f}-{bins[b + 1]:.1f} | {n} | {k} | {_ratio(k, n)} |")
    else:
        lines += ["", "No slot probabilities in `positions` output: no reliability table."]
    return "\n".join(lines)


def by_night(pooled: list[Pooled]) -> str:
    """The morning report after each night: how the fused passes move the decisions."""
    lines = [
        "| after night | flags (right) / truly misplaced | precision / recall | uncertain (of read items) "
        "| truly misplaced among the uncertain | items within 3 sigma x / y / z |",
        "|---|---|---|---|---|---|",
    ]
    moves = any(p.moved for p in pooled)
    if moves:  # the simulator moved items on a later night (n_moved): were they caught that morning?
        lines[0] += " moved since night 1: flagged / uncertain / moved |"
        lines[1] += "---|"
    for night, p in enumerate(pooled, start=1):
        within = "-"
        if p.item_err_xyz_m:
            within = " / ".join(f"{v:.0%}" for v in items_within(p, 3))
        lines.append(
            f"| {night} | {p.flagged} ({p.hits}) / {p.misplaced_truth} | {_ratio(p.hits, p.flagged)} / "
            f"{_ratio(p.found, p.misplaced_truth)} | {p.uncertain} ({_ratio(p.uncertain, p.read_items)}) | "
            f"{p.uncertain_misplaced} | {within} |"
            + (f" {p.moved_flagged} / {p.moved_uncertain} / {p.moved} |" if moves else "")
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--preset", default="aisle")
    parser.add_argument("--seeds", default="1-20", help="e.g. 1-20 or 21-40 or 1,3,5")
    parser.add_argument("--plugin", default="auto")
    parser.add_argument("--drop", action="append", default=[], choices=["surfaces", "reference_tags"])
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--label", default=None, help="docs block label (default: the seed range)")
    parser.add_argument("--write", action="store_true", help="store the table in docs/accuracy.md")
    parser.add_argument(
        "--save-raw",
        type=Path,
        default=None,
        metavar="FILE",
        help="also store each read item's confidence and truth as JSON (e.g. build/bench/misplacement-aisle-1-3.json)",
    )
    parser.add_argument(
        "--plots",
        type=Path,
        nargs="?",
        const=DEFAULT_OUT,
        default=None,
        metavar="DIR",
        help="draw the reliability diagram as PNG (default folder docs/img/accuracy)",
    )
    parser.add_argument(
        "--keep",
        type=Path,
        default=None,
        metavar="DIR",
        help="keep each pass's simulation and SQLite database in DIR (for a closer look afterwards)",
    )
    parser.add_argument(
        "--nights",
        type=int,
        default=1,
        metavar="N",
        help="read each scene on N successive nights into one database and report after each (default 1)",
    )
    args = parser.parse_args(argv)
    if args.nights < 1:
        parser.error("--nights must be at least 1")
    args.argv = sys.argv[1:] if argv is None else argv
    seeds = parse_seeds(args.seeds)
    uncertain_cmd = has_command("report", "uncertain")
    pooled = [Pooled() for _ in range(args.nights)]
    with tempfile.TemporaryDirectory(prefix="shelfscan-bench-") as tmp:
        work = Path(tmp) if args.keep is None else args.keep
        work.mkdir(parents=True, exist_ok=True)
        for i, seed in enumerate(seeds):
            print(
                f"bench_misplacement: {args.preset} seed {seed} ({i + 1}/{len(seeds)})",
                file=sys.stderr,
                flush=True,
            )
            one_seed(args.preset, seed, work, args, pooled, uncertain_cmd)
    body = table(pooled[-1], args, seeds)
    if args.nights > 1:
        body = f"{body}\n\nThe morning report after each night, pooled over the scenes:\n\n{by_night(pooled)}"
    print(body)
    label = args.label or f"{seeds[0]}-{seeds[-1]}"
    extra = "".join(f"-no-{d.replace('_', '-')}" for d in args.drop)
    if args.nights > 1:
        extra += f"-nights-{args.nights}"
    raw = {
        "command": f".venv/bin/python tests/benchmarks/bench_misplacement.py {' '.join(args.argv)}",
        "label": f"{args.preset}-{label}{extra}",
        "confidence": pooled[-1].confidence,
        "truly_misplaced": pooled[-1].truly_misplaced,
    }
    if args.save_raw is not None:
        args.save_raw.parent.mkdir(parents=True, exist_ok=True)
        args.save_raw.write_text(json.dumps(raw))
    if args.plots is not None:
        print(f"bench_misplacement: wrote {plot_reliability(raw, args.plots)}", file=sys.stderr)
    if args.write:
        replace_block("accuracy.md", f"misplacement-{args.preset}-{label}{extra}", body)


if __name__ == "__main__":
    main()
