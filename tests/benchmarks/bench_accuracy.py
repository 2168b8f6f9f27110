"""Accuracy of every installed localization plugin on the simulator presets and on real reads.

    .venv/bin/python tests/benchmarks/bench_accuracy.py [--plugins mrl,hologram,3dloc]
        [--presets mrl-2d,...] [--seeds N] [--boxes N] [--first-seed N] [--quick] [--no-write] [--blocks objects,...]
        [--set KEY=VALUE ...] [--adarf-dir DIR] [--save-errors FILE] [--plots [DIR]] [--calibrate]

For each preset and seed it simulates a pass, builds the plugin input exactly as the service does
(``shelfscan.localize.prepare.build_pass_data``), runs each plugin through the service's runner
(``shelfscan.localize.runner.localize_pass_data``) and scores every located tag against
truth.json beside the Cramér-Rao bound (``shelfscan.sim.crlb``). Then the same on the real AdaRF
passes (``SHELFSCAN_ADARF_DIR``; skipped when it is not set), and object-level scores on the 3DLoc
presets. Tables go to the ``per-tag``, ``adarf`` and ``objects`` blocks of docs/accuracy.md and the
``localize-speed`` block of docs/benchmarks.md, each under the command that made it.
Progress goes to stderr, the tables also to stdout. Not collected by pytest.

``--calibrate`` gives each pass the core's pass calibration first (reference tags, else
self-calibration, no prior), as a localize job does before any plugin runs; without it plugins get
no calibration (the tables made before it existed).

``--save-errors FILE`` also stores every located tag's signed error per preset and plugin as JSON
(under ``build/``, not committed), from which ``accuracy_plots.py`` draws the error CDFs without
running this again; ``--plots`` draws them at the end of the run (into docs/img/accuracy/).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import replace_block
from accuracy_data import ADARF_DIR, adarf_passes
from accuracy_plots import DEFAULT_ERRORS, DEFAULT_OUT, plot_error_cdfs
from accuracy_scoring import (
    ObjectScore,
    TrackFrame,
    percentiles,
    score_object,
    share_within,
    tag_errors_m,
    target_array,
    track_frame,
)
from shelfscan.errors import InputError
from shelfscan.localize.api import PassData
from shelfscan.localize.calibration import calibrate
from shelfscan.localize.prepare import build_pass_data
from shelfscan.localize.registry import PluginRegistry, installed
from shelfscan.localize.runner import localize_pass_data
from shelfscan.sim import preset_config, simulate
from shelfscan.sim.config import parse_override
from shelfscan.sim.crlb import tag_crlb_m

PRESETS = ("mrl-2d", "mrl-3d", "adarf", "3dloc-free", "3dloc-multipath", "3dloc-metal-wall", "aisle")
#: presets whose tags lie in the plane of one straight sweep: scored along track and in depth
PLANAR_PRESETS = {"mrl-2d", "adarf"}
OBJECT_PRESETS = ("3dloc-free", "3dloc-multipath", "3dloc-metal-wall")
#: passes per preset by default: enough tags for a P90 (the aisle has ~180 tags a pass)
DEFAULT_SEEDS = {"mrl-2d": 3, "mrl-3d": 3, "adarf": 20, "aisle": 1}
#: the papers' claims, as (limits per scored axis in m, share of tags that must be within them)
TAG_TARGETS = {
    "mrl-2d": ((0.05, 0.05), 0.90, "MRL: < 5 cm per axis for >= 90 % of tags"),
    "mrl-3d": ((0.07, 0.07, 0.12), 0.80, "MRL: X, Y < 7 cm and Z < 12 cm for >= 80 %"),
}
#: 3DLoc Sec. VI: object centroid mean error, and target-array centre (3DLoc vs its hologram baseline);
#: the paper has one multipath room, so the harsher 3dloc-metal-wall is held to the same numbers
CENTROID_TARGET_M = {"3dloc-free": 0.10, "3dloc-multipath": 0.153, "3dloc-metal-wall": 0.153}
ARRAY_CENTRE_TARGET_M = {
    room: {"3dloc": 0.08, "hologram": 0.167} for room in ("3dloc-multipath", "3dloc-metal-wall")
}
#: every block this script can write
BLOCKS = ("per-tag", "adarf", "objects", "localize-speed")
#: the data set's README: a plain per-channel hologram on all 24 experiments of the split
ADARF_REFERENCE = "plain hologram (data README, 24 experiments) | - | 2.5 / 4.9 | 9.5 / 23 | about +7 | - | -"


def progress(message: str) -> None:
    print(f"[bench_accuracy {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


@dataclass
class Score:
    """Everything measured for one plugin on one group of passes."""

    axes: tuple[str, ...]
    errors_m: list[np.ndarray] = field(default_factory=list)  # signed, per pass (n, d)
    crlb_m: list[np.ndarray] = field(default_factory=list)  # per read tag (n, d)
    #: the same with the reader's offsets known (a calibrated pass)
    crlb_cal_m: list[np.ndarray] = field(default_factory=list)
    tags_read: int = 0
    tags_located: int = 0
    seconds: float = 0.0
    reads: int = 0
    objects: list[ObjectScore] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    #: the plugin's "not located" reasons for tags, counted
    reasons: Counter[str] = field(default_factory=Counter)

    def main_reason(self) -> str:
        """The commonest not-located reason, shortened for a table cell."""
        if not self.reasons:
            return ""
        text = self.reasons.most_common(1)[0][0].replace("|", "/")
        return f"; mostly: {text[:90]}{'...' if len(text) > 90 else ''}"

    def all_errors(self) -> np.ndarray:
        return np.concatenate(self.errors_m) if self.errors_m else np.zeros((0, len(self.axes)))

    def all_crlb(self) -> np.ndarray:
        return np.concatenate(self.crlb_m) if self.crlb_m else np.zeros((0, len(self.axes)))

    def all_crlb_cal(self) -> np.ndarray:
        return np.concatenate(self.crlb_cal_m) if self.crlb_cal_m else np.zeros((0, len(self.axes)))


#: set by ``--calibrate``: give each pass the core's pass calibration, as a localize job does
CALIBRATE = {"on": False}


def with_calibration(data: PassData) -> PassData:
    """``data`` with the core's calibration (no prior) where ``--calibrate`` asks for it, as the service gives it."""
    return dataclasses.replace(data, calibration=calibrate(data)) if CALIBRATE["on"] else data


def select_plugins(registry: PluginRegistry, wanted: Sequence[str] | None) -> list[str]:
    names = registry.names()
    if wanted is None:
        return names
    missing = [w for w in wanted if w not in names]
    if missing:
        progress(f"not installed, skipped: {', '.join(missing)} (installed: {', '.join(names) or 'none'})")
    return [w for w in wanted if w in names]


def frame_of(data: PassData) -> TrackFrame:
    """The pass's longest sweep, or the best line through all antenna positions."""
    if data.sweeps:
        s = max(data.sweeps, key=lambda s: s.length_m)
        return TrackFrame(np.asarray(s.start_m, float), np.asarray(s.direction, float))
    return track_frame(np.concatenate([g.antenna_xyz_m for g in data.groups]))


def planar_crlb(bound_xyz_m: np.ndarray, frame: TrackFrame) -> np.ndarray:
    """Along-track and depth bounds from per-map-axis bounds: the map axes nearest each direction.

    Exact for the planar presets, whose track runs along a map axis and whose tags lie in the
    antenna's horizontal plane (the bound is then infinite on z and finite on the other two).
    """
    along = int(np.argmax(np.abs(frame.direction)))
    depth = next(i for i in np.argsort(-np.abs(np.cross([0.0, 0.0, 1.0], frame.direction))) if i != along)
    return bound_xyz_m[:, [along, depth]]


def run_one(name: str, data: PassData, registry: PluginRegistry):  # type: ignore[no-untyped-def]
    outcome = localize_pass_data(data, plugin=name, registry=registry)
    run = outcome.runs[0]
    return run.result, run.seconds


def bench_preset(
    preset: str, seeds: Sequence[int], plugins: list[str], registry: PluginRegistry, overrides: dict
) -> dict[str, Score]:
    planar = preset in PLANAR_PRESETS
    axes = ("along", "depth") if planar else ("x", "y", "z")
    scores = {p: Score(axes) for p in plugins}
    for seed in seeds:
        sim = simulate(preset, seed, **overrides)
        data = with_calibration(build_pass_data(sim.pass_id, sim.reads, sim.layout))
        frame = frame_of(data) if planar else None
        truth_tags = {k.upper(): v for k, v in sim.truth["tags"].items()}
        read = [e for e in data.epcs() if e in truth_tags]
        bound = np.array([tag_crlb_m(sim, e) for e in read]).reshape(-1, 3)
        bound_cal = np.array([tag_crlb_m(sim, e, offsets_known=True) for e in read]).reshape(-1, 3)
        if planar:
            bound = planar_crlb(bound, frame)
            bound_cal = planar_crlb(bound_cal, frame)
        n_reads = sum(g.n for g in data.groups)
        reads_per_epc: dict[str, int] = {}
        for g in data.groups:
            reads_per_epc[g.epc] = reads_per_epc.get(g.epc, 0) + g.n
        for name in plugins:
            progress(f"{preset} seed {seed}: {name} on {len(read)} tags, {n_reads} reads")
            score = scores[name]
            try:
                result, seconds = run_one(name, data, registry)
            except Exception as exc:  # noqa: BLE001 - one plugin's failure is a result, not the end of the run
                score.failures.append(f"seed {seed}: {type(exc).__name__}: {exc}")
                progress(f"  failed: {type(exc).__name__}: {exc}")
                continue
            estimates = {t.epc: np.asarray(t.position_m, float) for t in result.tags}
            _, err = tag_errors_m(estimates, truth_tags, frame)
            score.reasons.update(n.reason for n in result.not_located if n.kind == "tag")
            score.errors_m.append(err)
            score.crlb_m.append(bound)
            score.crlb_cal_m.append(bound_cal)
            score.tags_read += len(read)
            score.tags_located += err.shape[0]
            score.seconds += seconds
            score.reads += n_reads
            if preset in OBJECT_PRESETS:
                items = {i.item_id: i for i in result.items}
                for item in sim.layout["items"]:
                    iid = item["item_id"]
                    est = items.get(iid)
                    score.objects.append(
                        score_object(
                            iid,
                            target_array(item["tags"], reads_per_epc),
                            truth_tags,
                            sim.truth["items"][iid],
                            estimates,
                            None if est is None else np.asarray(est.position_m, float),
                            None if est is None else est.orientation,
                            () if est is None else est.orientation_candidates,
                        )
                    )
    return scores


def bench_adarf(
    plugins: list[str], registry: PluginRegistry, limit: int | None, root: Path | None = ADARF_DIR
) -> tuple[dict[str, Score], int] | None:
    passes = list(adarf_passes(root))
    if not passes:
        progress(f"real data absent ({root or 'set SHELFSCAN_ADARF_DIR or --adarf-dir'}): AdaRF skipped")
        return None
    if limit is not None:
        passes = passes[:limit]
    scores = {p: Score(("along", "depth")) for p in plugins}
    for rp in passes:
        data = with_calibration(build_pass_data(rp.truth.get("pass_id", rp.name), rp.reads, rp.layout))
        truth_tags = {k.upper(): v for k, v in rp.truth["tags"].items()}
        frame = frame_of(data) if rp.truth.get("plane_2d") else None
        read = [e for e in data.epcs() if e in truth_tags]
        n_reads = sum(g.n for g in data.groups)
        for name in plugins:
            progress(f"adarf {rp.name}: {name} on {len(read)} tags, {n_reads} reads")
            score = scores[name]
            try:
                result, seconds = run_one(name, data, registry)
            except Exception as exc:  # noqa: BLE001 - as above
                score.failures.append(f"{rp.name}: {type(exc).__name__}: {exc}")
                progress(f"  failed: {type(exc).__name__}: {exc}")
                continue
            estimates = {t.epc: np.asarray(t.position_m, float) for t in result.tags}
            _, err = tag_errors_m(estimates, truth_tags, frame)
            score.reasons.update(n.reason for n in result.not_located if n.kind == "tag")
            score.errors_m.append(err)
            score.tags_read += len(read)
            score.tags_located += err.shape[0]
            score.seconds += seconds
            score.reads += n_reads
    return scores, len(passes)


def cm(values: np.ndarray, digits: int = 1) -> str:
    return " / ".join("-" if not np.isfinite(v) else f"{100 * v:.{digits}f}" for v in np.atleast_1d(values))


def rate(score: Score) -> str:
    """Reads per second of plugin time; "-" when it located nothing (a quick refusal is no speed)."""
    return f"{score.reads / score.seconds:,.0f}" if score.seconds > 0 and score.tags_located else "-"


def per_tag_table(results: dict[str, dict[str, Score]]) -> str:
    lines = [
        (
            "| preset | plugin | tags located | axes | median abs error (cm) | P80 (cm) | P90 (cm) "
            "| error norm median / P90 (cm) | CRLB median (cm) | calibrated CRLB median (cm) "
            "| median error / calibrated CRLB | paper target | time (s) | reads/s |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for preset, scores in results.items():
        for name, s in scores.items():
            if s.failures and not s.errors_m:
                lines.append(f"| {preset} | {name} | failed: {s.failures[0]} |" + " |" * 11)
                continue
            e = np.abs(s.all_errors())
            p = percentiles(e)
            norm = percentiles(np.linalg.norm(e, axis=1)) if e.shape[0] else np.full(3, np.nan)
            crlb = np.median(s.all_crlb(), axis=0) if s.all_crlb().shape[0] else np.full(len(s.axes), np.nan)
            crlb_cal = (
                np.median(s.all_crlb_cal(), axis=0)
                if s.all_crlb_cal().shape[0]
                else np.full(len(s.axes), np.nan)
            )
            ratio = " / ".join(f"{v:,.0f}" if np.isfinite(v) else "-" for v in p[0] / crlb_cal)
            target = "-"
            if preset in TAG_TARGETS and s.tags_read:
                limits, share, text = TAG_TARGETS[preset]
                # tags not located count as outside the limits
                got = (share_within(e, limits) * e.shape[0] if e.shape[0] else 0.0) / s.tags_read
                verdict = "met" if got >= share else "not met"
                target = f"{100 * got:.0f} % of read tags within ({text}): {verdict}"
            fails = f" ({len(s.failures)} runs failed)" if s.failures else ""
            if s.tags_located < s.tags_read:
                fails += s.main_reason()
            lines.append(
                f"| {preset} | {name} | {s.tags_located}/{s.tags_read}{fails} | {'/'.join(s.axes)} | {cm(p[0])} "
                f"| {cm(p[1])} | {cm(p[2])} | {cm(norm[[0, 2]])} | {cm(crlb, 2)} | {cm(crlb_cal, 2)} | {ratio} "
                f"| {target} | {s.seconds:.1f} "
                f"| {rate(s)} |"
            )
    return "\n".join(lines)


def adarf_table(scores: dict[str, Score], n_passes: int) -> str:
    lines = [
        (
            "| method | tags located | along-track median / P90 (cm) | depth median / P90 (cm) "
            "| depth bias, mean signed (cm) | time (s) | reads/s |"
        ),
        "|---|---|---|---|---|---|---|",
        f"| {ADARF_REFERENCE} |",
    ]
    for name, s in scores.items():
        e = s.all_errors()
        if e.shape[0] == 0:
            why = s.failures[0] if s.failures else "no tag located" + s.main_reason()
            lines.append(f"| {name} ({n_passes} experiments) | 0/{s.tags_read}: {why} | - | - | - | - | - |")
            continue
        a = percentiles(np.abs(e), (50, 90))
        lines.append(
            f"| {name} ({n_passes} experiments) | {s.tags_located}/{s.tags_read} | {cm(a[:, 0])} | {cm(a[:, 1])} "
            f"| {100 * e[:, 1].mean():+.1f} | {s.seconds:.1f} | {rate(s)} |"
        )
    return "\n".join(lines)


def objects_table(results: dict[str, dict[str, Score]]) -> str:
    lines = [
        (
            "| preset | plugin | boxes (item located) | centroid error mean (cm) | target-array centre error mean (cm) "
            "| up axis correct (of boxes given an orientation) | orientation ambiguous | yaw error median (deg) "
            "| paper | time (s) | reads/s |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for preset in OBJECT_PRESETS:
        for name, s in results.get(preset, {}).items():
            objs = s.objects
            if not objs:
                lines.append(
                    f"| {preset} | {name} | 0 | - | - | - | - | - | {'; '.join(s.failures[:1]) or '-'} | - | - |"
                )
                continue
            cen = np.array([o.centroid_error_m for o in objs])
            arr = np.array([o.array_centre_error_m for o in objs])
            ups = [o.up_axis_correct for o in objs if o.up_axis_correct is not None]
            yaw = np.array([o.yaw_error_rad for o in objs if np.isfinite(o.yaw_error_rad)])
            paper = []
            if preset in CENTROID_TARGET_M and name == "3dloc":
                paper.append(f"centroid <= {100 * CENTROID_TARGET_M[preset]:.1f} cm")
            if name in ARRAY_CENTRE_TARGET_M.get(preset, {}):
                paper.append(f"array centre {100 * ARRAY_CENTRE_TARGET_M[preset][name]:.1f} cm")
            located = int(np.isfinite(cen).sum())
            ambiguous = sum(o.orientation_ambiguous for o in objs)
            with_posterior = sum(np.isfinite(o.orientation_confidence) for o in objs)
            amb = (
                f"{ambiguous}/{located} ({100 * ambiguous / located:.0f} %)"
                if with_posterior and located
                else "-"
            )
            lines.append(
                f"| {preset} | {name} | {len(objs)} ({located}) "
                f"| {cm(np.nanmean(cen)) if located else '-'} "
                f"| {cm(np.nanmean(arr)) if np.isfinite(arr).any() else '-'} "
                f"| {f'{100 * np.mean(ups):.1f} % ({sum(ups)}/{len(ups)})' if ups else 'no orientation'} | {amb} "
                f"| {f'{np.degrees(np.median(yaw)):.1f}' if yaw.size else '-'} | {'; '.join(paper) or '-'} | {s.seconds:.1f} | {rate(s)} |"
            )
    return "\n".join(lines)


#: confidence bins of the reliability table: [lower, upper)
RELIABILITY_BINS = (0.0, 0.5, 0.8, 0.95, 0.99, 0.999, 1.0 + 1e-12)


def reliability_table(results: dict[str, dict[str, Score]]) -> str | None:
    """Among boxes whose most probable orientation candidate has probability p in a bin: how many, the
    mean p, and the share whose up axis is right (a calibrated posterior has the two about equal)."""
    rows = []
    for preset in OBJECT_PRESETS:
        for name, s in results.get(preset, {}).items():
            scored = [
                o
                for o in s.objects
                if np.isfinite(o.orientation_confidence) and o.best_candidate_up_correct is not None
            ]
            if not scored:
                continue
            conf = np.array([o.orientation_confidence for o in scored])
            right = np.array([bool(o.best_candidate_up_correct) for o in scored])
            for lo, hi in zip(RELIABILITY_BINS[:-1], RELIABILITY_BINS[1:]):
                inside = (conf >= lo) & (conf < hi)
                if not inside.any():
                    continue
                upper = "1" if hi > 1 else f"{hi:g}"
                rows.append(
                    f"| {preset} | {name} | [{lo:g}, {upper}{']' if hi > 1 else ')'} | {int(inside.sum())} "
                    f"| {conf[inside].mean():.3f} | {right[inside].mean():.3f} ({int(right[inside].sum())}) |"
                )
            brier = float(np.mean((conf - right) ** 2))
            rows.append(
                f"| {preset} | {name} | all | {conf.size} | {conf.mean():.3f} | {right.mean():.3f} (Brier {brier:.3f}) |"
            )
    if not rows:
        return None
    head = [
        "| preset | plugin | confidence p of the most probable flip state | boxes | mean p | share with the right up axis |",
        "|---|---|---|---|---|---|",
    ]
    return "\n".join(head + rows)


def speed_table(results: dict[str, dict[str, Score]]) -> str | None:
    rows = []
    for preset, scores in results.items():
        m, h = scores.get("mrl"), scores.get("hologram")
        if (
            m is None
            or h is None
            or m.seconds <= 0
            or h.seconds <= 0
            or not (m.tags_located and h.tags_located)
        ):
            continue  # a plugin that located nothing has no speed to compare
        rm, rh = m.reads / m.seconds, h.reads / h.seconds
        rows.append(f"| {preset} | {rm:,.0f} | {rh:,.0f} | {rm / rh:.1f} |")
    if not rows:
        return None
    head = ["| preset | mrl reads/s | hologram reads/s | mrl / hologram |", "|---|---|---|---|"]
    return "\n".join(head + rows)


def errors_document(results: dict[str, dict[str, Score]], command: str) -> dict:
    """The raw errors ``--save-errors`` stores: per preset and plugin, the scored axes, every
    located tag's signed error (m) and the number of tags read."""
    return {
        "command": command,
        "presets": {
            preset: {
                name: {"axes": list(s.axes), "errors_m": s.all_errors().tolist(), "tags_read": s.tags_read}
                for name, s in scores.items()
            }
            for preset, scores in results.items()
        },
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--plugins", help="comma-separated plugin names (default: every installed plugin)")
    parser.add_argument("--presets", default=",".join(PRESETS), help="comma-separated simulator presets")
    parser.add_argument(
        "--seeds",
        type=int,
        default=None,
        help="simulated passes per preset other than the 3DLoc ones (default: mrl-2d 3, "
        "mrl-3d 3, adarf 20, aisle 1, others 2)",
    )
    parser.add_argument(
        "--boxes",
        type=int,
        default=20,
        help="3DLoc presets: boxes in random orientations, one pass each (default 20)",
    )
    parser.add_argument(
        "--boxes-per-pass",
        type=int,
        default=1,
        help="3DLoc presets: boxes in each pass (the simulator's n_boxes, 0.7 m apart; default 1), so that "
        "--boxes passes hold --boxes times this many boxes",
    )
    parser.add_argument(
        "--first-seed",
        type=int,
        default=1,
        help="first simulator seed (default 1); e.g. 21 with --boxes 20 scores seeds the default run never sees",
    )
    parser.add_argument(
        "--objects-block",
        default="objects",
        help="name of the docs/accuracy.md block the objects table goes to (default objects), so that "
        "development and held-out seed ranges each keep their own",
    )
    parser.add_argument("--quick", action="store_true", help="1 seed, 5 boxes, 2 AdaRF experiments")
    parser.add_argument("--no-write", action="store_true", help="print the tables, leave the docs alone")
    parser.add_argument(
        "--blocks",
        default=",".join(BLOCKS),
        help=f"comma-separated blocks to write (default: all of {', '.join(BLOCKS)}); "
        "without adarf the AdaRF passes are not run",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="simulator override for every preset, as `shelfscan simulate --set` (repeatable)",
    )
    parser.add_argument(
        "--adarf-dir",
        type=Path,
        default=ADARF_DIR,
        help="folder of the AdaRF experiments (default: SHELFSCAN_ADARF_DIR)",
    )
    parser.add_argument(
        "--save-errors",
        type=Path,
        default=None,
        metavar="FILE",
        help=f"also store the raw per-tag errors as JSON (e.g. {DEFAULT_ERRORS.relative_to(DEFAULT_ERRORS.parents[2])})",
    )
    parser.add_argument(
        "--plots",
        type=Path,
        nargs="?",
        const=DEFAULT_OUT,
        default=None,
        metavar="DIR",
        help=f"draw the per-preset error CDFs as PNG (default folder {DEFAULT_OUT.relative_to(DEFAULT_OUT.parents[2])})",
    )
    parser.add_argument(
        "--calibrate",
        action="store_true",
        help="give every pass the core's pass calibration first, as a localize job of the service does "
        "(the tables in docs/ say whether they were made with it)",
    )
    args = parser.parse_args(argv)
    CALIBRATE["on"] = args.calibrate
    try:
        overrides = dict(parse_override(text) for text in args.overrides)
        for preset in (p for p in args.presets.split(",") if p):
            preset_config(preset, **overrides)  # an unknown preset or override fails here, not mid-run
    except InputError as exc:
        parser.error(str(exc))
    blocks_wanted = {b for b in args.blocks.split(",") if b}
    unknown = sorted(blocks_wanted - set(BLOCKS))
    if unknown:
        parser.error(f"unknown block(s) {', '.join(unknown)}; blocks: {', '.join(BLOCKS)}")
    command = "python tests/benchmarks/bench_accuracy.py" + "".join(
        f" {shlex.quote(a)}" for a in (sys.argv[1:] if argv is None else argv)
    )
    seeds = 1 if args.quick else args.seeds
    boxes = 5 if args.quick else args.boxes

    registry = installed()
    registry.report_errors()
    plugins = select_plugins(registry, args.plugins.split(",") if args.plugins else None)
    if not plugins:
        progress("no plugin to benchmark")
        return 1
    presets = [p for p in args.presets.split(",") if p]
    started = time.perf_counter()
    results: dict[str, dict[str, Score]] = {}
    for preset in presets:
        n = (
            boxes
            if preset in OBJECT_PRESETS
            else seeds
            if seeds is not None
            else DEFAULT_SEEDS.get(preset, 2)
        )
        per_preset = overrides
        if preset in OBJECT_PRESETS and args.boxes_per_pass != 1:
            per_preset = {**overrides, "n_boxes": args.boxes_per_pass}
        results[preset] = bench_preset(
            preset, range(args.first_seed, args.first_seed + n), plugins, registry, per_preset
        )
    adarf = (
        bench_adarf(plugins, registry, 2 if args.quick else None, args.adarf_dir)
        if "adarf" in blocks_wanted
        else None
    )
    elapsed = time.perf_counter() - started

    header = f"Command: `.venv/bin/python {command[len('python ') :]}` ({elapsed / 60:.1f} min on this machine)\n\n"
    per_tag = header + (
        "Absolute error per axis over all located tags; `along/depth` presets lie in one sweep's plane and "
        "are scored along the track and in distance from it. CRLB: median over read tags of the per-axis "
        "Cramér-Rao bound (`shelfscan.sim.crlb.tag_crlb_m`, the simulator's own noise); it takes the reported "
        "antenna positions as exact, so odometry error (which the simulator adds) is not in it. Calibrated CRLB: "
        "the same with the reader's per-(antenna, channel) offsets known, one tag phase per antenna left "
        "unknown (`offsets_known=True`): the bound a calibrated coherent method works against; the ratio is the "
        "median absolute error over that median bound, per axis. Targets count "
        "tags not located as misses. Time: plugin run time summed over passes; reads/s = reads handed to the "
        "plugin / that time.\n\n" + per_tag_table(results)
    )
    print(per_tag)
    blocks = {("accuracy.md", "per-tag"): per_tag}
    if adarf is not None:
        adarf_scores, n_passes = adarf
        text = header + (
            f"{n_passes} AdaRF test experiments (one antenna, 50 stops 2 cm apart, 8 channels); scored "
            "along the track and in depth from it (`plane_2d`). Depth bias > 0: placed too far from "
            "the track.\n\n" + adarf_table(adarf_scores, n_passes)
        )
        print(text)
        blocks[("accuracy.md", "adarf")] = text
    if any(p in results for p in OBJECT_PRESETS):
        text = header + (
            f"{'One box' if args.boxes_per_pass == 1 else f'{args.boxes_per_pass} boxes'} a pass in random "
            "orientations. Target array: the box's tag array with the most reads. "
            "Array centre = mean of the plugin's located tags of that array (the hologram locates tags "
            "only; it has no orientation, and its item position is the mean of its located tags). Up axis correct "
            "counts the boxes given an orientation; ambiguous boxes (the plugin's posterior below its threshold: "
            "candidates, no orientation) keep their position and stay in the centroid means.\n\n"
            + objects_table(results)
        )
        reliability = reliability_table(results)
        if reliability is not None:
            text += (
                "\n\nOrientation reliability: every located box with a posterior over its flip states, binned by "
                "the probability of the most probable one (whether or not it reached the plugin's threshold and was "
                "reported); right = that flip state's up axis is the true one.\n\n" + reliability
            )
        print(text)
        blocks[("accuracy.md", args.objects_block)] = text
    speed = speed_table(results)
    if speed is not None:
        text = header + "The MRL paper's speed claim: the same passes as the per-tag table.\n\n" + speed
        print(text)
        blocks[("benchmarks.md", "localize-speed")] = text
    raw = errors_document(results, f".venv/bin/{command}")
    if args.save_errors is not None:
        args.save_errors.parent.mkdir(parents=True, exist_ok=True)
        args.save_errors.write_text(json.dumps(raw))
        progress(f"wrote the raw errors to {args.save_errors}")
    if args.plots is not None:
        for path in plot_error_cdfs(raw, args.plots):
            progress(f"wrote {path}")
    if not args.no_write:
        for (page, name), body in blocks.items():
            if (name if name != args.objects_block else "objects") not in blocks_wanted:
                continue
            replace_block(page, name, body)
            progress(f"wrote block {name} of docs/{page}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
