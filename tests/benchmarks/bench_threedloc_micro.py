"""3DLoc's micro-benchmarks on the shared simulator: multipath suppression on/off (Fig. 13) and the
window size of Algorithm 1 (Fig. 12), plus the object-level numbers of the ``3dloc`` plugin alone.

    .venv/bin/python tests/benchmarks/bench_threedloc_micro.py [--seeds 5] [--boxes 4] [--no-write]

For each preset (``3dloc-free``, ``3dloc-multipath``, ``3dloc-metal-wall``) and seed it simulates one pass of ``--boxes``
boxes in random orientations (``shelfscan.sim.simulate``), builds the plugin input as the service
does (``build_pass_data``) and runs ``3dloc`` with the parameters under test. Per tag (Fig. 13
style): the error of each array tag's own AoA line on the horizontal sweep, ``hypot`` of the foot
point and distance errors, over all tags and over the tags whose face looks at the track (face
normal within 60 degrees of the direction to the antenna). Per object: centroid error,
target-array-centre error (the array with the most reads, as ``bench_accuracy.py`` scores it), up
axis, yaw. The table goes to the ``3dloc-micro`` block of docs/accuracy.md under this command;
progress on stderr. Not collected by pytest.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation
from shelfscan.localize.prepare import build_pass_data
from shelfscan.sim import simulate
from shelfscan_threedloc.plugin import ThreeDLocLocalizer, ThreeDLocParams
from shelfscan_threedloc.sweeps import best_lines

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import replace_block

PRESETS = ("3dloc-free", "3dloc-multipath", "3dloc-metal-wall")
#: the presets with reflectors, where the window size of Algorithm 1 matters
MULTIPATH_PRESETS = ("3dloc-multipath", "3dloc-metal-wall")
WINDOWS_M = (0.05, 0.10, 0.15, 0.20, 0.25, 0.30)


def face_normal(offset_m: np.ndarray, dims_m: np.ndarray) -> np.ndarray:
    o = np.asarray(offset_m, dtype=float)
    k = int(np.argmax(np.abs(o) / (0.5 * np.asarray(dims_m, dtype=float))))
    n = np.zeros(3)
    n[k] = np.sign(o[k])
    return n


def wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def per_tag_errors(sim, data, params: ThreeDLocParams) -> tuple[np.ndarray, np.ndarray]:
    """2D error of each array tag's own line on the horizontal sweep, and whether it faces the track."""
    sweeps = [s for s in data.sweeps if s.kind == "horizontal"]
    lines = best_lines(data.groups, sweeps, params.sweep_settings())
    errors, facing = [], []
    for item_id, truth in sim.truth["items"].items():
        rot = Rotation.from_quat(truth["orientation"]["quaternion_xyzw"]).as_matrix()
        item = data.items[item_id]
        for t in item.tags:
            tl = lines.get(t.epc)
            if tl is None:
                continue
            xyz = np.asarray(sim.truth["tags"][t.epc]) - tl.sweep.start_m
            s0 = xyz @ tl.sweep.direction
            d0 = np.linalg.norm(xyz - s0 * tl.sweep.direction)
            errors.append(np.hypot(tl.line.foot_m - s0, tl.line.distance_m - d0))
            to_track = -np.asarray(
                tl.sweep.boresight if np.all(np.isfinite(tl.sweep.boresight)) else [0, 1, 0]
            )
            facing.append((rot @ face_normal(t.offset_m, item.dims_m)) @ to_track >= 0.5)
    return np.array(errors), np.array(facing, dtype=bool)


def object_scores(sim, data, result) -> list[dict]:
    est = {i.item_id: i for i in result.items}
    tags = {t.epc: t.position_m for t in result.tags}
    reads = {}
    for g in data.groups:
        reads[g.epc] = reads.get(g.epc, 0) + g.n
    out = []
    for item_id, truth in sim.truth["items"].items():
        item = data.items[item_id]
        arrays = sorted({t.array for t in item.tags})
        target = max(arrays, key=lambda a: sum(reads.get(t.epc, 0) for t in item.tags if t.array == a))
        epcs = [t.epc for t in item.tags if t.array == target]
        true_centre = np.mean([sim.truth["tags"][e] for e in epcs], axis=0)
        if item_id not in est:
            out.append({"located": False})
            continue
        it = est[item_id]
        centre = (
            np.mean([tags[e] for e in epcs if e in tags], axis=0) if any(e in tags for e in epcs) else None
        )
        out.append(
            {
                "located": True,
                "centroid_m": float(np.linalg.norm(it.position_m - np.asarray(truth["position_m"]))),
                "array_m": float(np.linalg.norm(centre - true_centre)) if centre is not None else np.nan,
                # None: the posterior left the orientation ambiguous (candidates only, no orientation)
                "up_ok": None
                if it.orientation is None
                else it.orientation.up_axis == truth["orientation"]["up_axis"],
                "yaw_rad": np.nan
                if it.orientation is None
                else abs(wrap(it.orientation.yaw_rad - truth["orientation"]["yaw_rad"])),
            }
        )
    return out


def summarise(objs: list[dict]) -> str:
    loc = [o for o in objs if o["located"]]
    n = len(objs)
    if not loc:
        return f"0/{n} | - | - | - | - | -"
    c = np.array([o["centroid_m"] for o in loc]) * 100
    a = np.array([o["array_m"] for o in loc]) * 100
    up = sum(o["up_ok"] is True for o in loc)
    ambiguous = sum(o["up_ok"] is None for o in loc)
    yaw = np.degrees([o["yaw_rad"] for o in loc if o["up_ok"]])
    yaw_s = f"{np.median(yaw):.1f}" if len(yaw) else "-"
    return (
        f"{len(loc)}/{n} | {c.mean():.1f} / {np.median(c):.1f} | {np.nanmean(a):.1f} / {np.nanmedian(a):.1f} | "
        f"{up}/{n}{f' ({ambiguous} ambiguous)' if ambiguous else ''} | {yaw_s}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--boxes", type=int, default=4)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    command = ".venv/bin/python tests/benchmarks/bench_threedloc_micro.py " + shlex.join(
        [f"--seeds={args.seeds}", f"--boxes={args.boxes}"]
    )
    plugin = ThreeDLocLocalizer()
    configs = {
        "suppression on (w = 15 cm), rigid phase refinement": ThreeDLocParams(),
        "suppression off, rigid phase refinement": ThreeDLocParams(suppression=False),
        "suppression on, Eq. 8's pose (refine=none)": ThreeDLocParams(refine="none"),
        "suppression on, Eq. 8 as the paper (target array, no tag weights, refine=none)": ThreeDLocParams(
            fit_tags="target", tag_weighting="none", refine="none"
        ),
    }
    # Fig. 12 is about Algorithm 1's window: measured on Eq. 8's pose, before the refinement.
    window_configs = {w: ThreeDLocParams(window_m=w, refine="none") for w in WINDOWS_M}
    rows_a, rows_b = [], []
    t0 = time.time()
    for preset in PRESETS:
        tag_err = {k: [] for k in configs}
        tag_face = {k: [] for k in configs}
        objs = {k: [] for k in configs}
        win_tag: dict[float, list] = {w: [] for w in WINDOWS_M}
        win_obj: dict[float, list] = {w: [] for w in WINDOWS_M}
        for seed in range(args.seeds):
            sim = simulate(preset, seed, n_boxes=args.boxes)
            data = build_pass_data(sim.pass_id, sim.reads, sim.layout)
            for name, params in configs.items():
                e, f = per_tag_errors(sim, data, params)
                tag_err[name].append(e)
                tag_face[name].append(f)
                objs[name] += object_scores(sim, data, plugin.localize(data, params))
            if preset in MULTIPATH_PRESETS:
                for w, params in window_configs.items():
                    win_tag[w].append(per_tag_errors(sim, data, params)[0])
                    win_obj[w] += object_scores(sim, data, plugin.localize(data, params))
            print(f"{preset} seed {seed} done ({time.time() - t0:.0f} s)", file=sys.stderr)
        for name in configs:
            e, f = np.concatenate(tag_err[name]) * 100, np.concatenate(tag_face[name])
            rows_a.append(
                f"| {preset} | {name} | {np.mean(e):.1f} / {np.median(e):.1f} | "
                f"{np.mean(e[f]):.1f} / {np.median(e[f]):.1f} ({f.sum()}) | {summarise(objs[name])} |"
            )
        for w in WINDOWS_M if preset in MULTIPATH_PRESETS else ():
            e = np.concatenate(win_tag[w]) * 100
            rows_b.append(
                f"| {preset} | {w * 100:.0f} | {np.mean(e):.1f} / {np.median(e):.1f} | "
                f"{summarise(win_obj[w])} |"
            )
    n_boxes = args.seeds * args.boxes
    body = "\n".join(
        [
            "```",
            command,
            "```",
            "",
            (
                f"{n_boxes} boxes per preset ({args.seeds} seeds x {args.boxes} boxes, random up axis and yaw). "
                "Per tag: error (cm, mean / median) of each array tag's own AoA line on the horizontal sweep, "
                'hypot of foot-point and distance errors; "facing" = tags whose face normal is within 60 deg of '
                "the direction to the track (count in brackets). Objects: located, centroid error and "
                "target-array-centre error (cm, mean / median), up axis correct (ambiguous boxes, given candidates "
                "but no orientation, count as not correct and are named), median yaw error (deg, boxes with the "
                "right up axis)."
            ),
            "",
            "(a) With and without multipath suppression (Algorithm 1; paper Fig. 13)",
            "",
            "| preset | 3dloc | per tag, all | per tag, facing | located | centroid | array centre | up axis | yaw |",
            "|---|---|---|---|---|---|---|---|---|",
            *rows_a,
            "",
            "(b) Window size of Algorithm 1 on the multipath presets (paper Fig. 12), on Eq. 8's pose (refine=none)",
            "",
            "| preset | window (cm) | per tag, all | located | centroid | array centre | up axis | yaw |",
            "|---|---|---|---|---|---|---|---|",
            *rows_b,
            "",
            (
                "Paper targets (Sec. V): object centroid mean 10 cm free space, 15.3 cm multipath; array centre "
                "8 cm in multipath (hologram 16.7 cm); Fig. 12 minimum at w = 15 cm; Fig. 13 T2 45 -> 15 cm."
            ),
        ]
    )
    print(body)
    if not args.no_write:
        replace_block("accuracy.md", "3dloc-micro", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
