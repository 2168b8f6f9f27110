"""Plots of the accuracy benchmarks' raw results, for docs/accuracy.md.

    .venv/bin/python tests/benchmarks/accuracy_plots.py [--errors build/bench/accuracy-errors.json]
        [--reliability build/bench/misplacement-aisle-1-2.json ...] [--out docs/img/accuracy]

``bench_accuracy.py --save-errors`` and ``bench_misplacement.py --save-raw`` write the raw numbers
(signed per-tag errors; per-item confidence and truth) as JSON under ``build/`` (not committed);
this script turns them into PNGs without running a benchmark again. The benchmarks' ``--plots``
calls the same functions at the end of a run.

- ``error-cdf-<preset>.png``: per preset, the empirical CDF of the per-tag error (its norm, and
  each scored axis) for every method, over the tags *read*: a tag a method did not locate counts
  as an infinite error, so that method's curve stops below 1.
- ``reliability-<label>.png``: the misplacement confidence ``1 - P(assigned slot)`` of every read
  item, binned, against the share of the bin truly misplaced (a reliable confidence lies on the
  diagonal), with the item count per bin beneath.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
DEFAULT_ERRORS = REPO / "build" / "bench" / "accuracy-errors.json"
DEFAULT_OUT = REPO / "docs" / "img" / "accuracy"
#: the reliability diagram's bins of 1 - P(assigned), as bench_misplacement's table
RELIABILITY_BINS = np.linspace(0.0, 1.0, 6)


def ecdf_over_read(values: np.ndarray, n_read: int) -> tuple[np.ndarray, np.ndarray]:
    """Sorted ``values`` and the share of the ``n_read`` tags at or below each.

    ``F(x) = #{i : v_i <= x} / n_read``; tags read but not located (``n_read - len(values)``)
    never enter the count, so ``F`` tops out at ``len(values) / n_read``.
    """
    v = np.sort(np.asarray(values, dtype=float).ravel())
    if n_read < v.size:
        raise ValueError(f"{v.size} errors for {n_read} tags read")
    return v, np.arange(1, v.size + 1, dtype=float) / max(n_read, 1)


def reliability_bins(
    confidence: np.ndarray, truly: np.ndarray, bins: np.ndarray = RELIABILITY_BINS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per bin of ``confidence``: its mean confidence, the share truly misplaced and the count.

    Empty bins give NaN for the first two. The last bin is closed (a confidence of 1 falls in it).
    """
    c = np.asarray(confidence, dtype=float)
    t = np.asarray(truly, dtype=bool)
    idx = np.clip(np.digitize(c, bins[1:-1]), 0, len(bins) - 2)
    count = np.bincount(idx, minlength=len(bins) - 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_c = np.bincount(idx, weights=c, minlength=len(bins) - 1) / count
        share = np.bincount(idx, weights=t.astype(float), minlength=len(bins) - 1) / count
    return mean_c, share, count


def _pyplot():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    return plt


def _caption(fig, text: str) -> float:  # type: ignore[no-untyped-def]
    """The command that made the figure, wrapped to its width, at the bottom; returns the height
    (figure fraction) it takes."""
    import textwrap

    width_in, height_in = fig.get_size_inches()
    lines = textwrap.wrap(text, width=max(40, int(width_in * 19))) or [""]
    fig.text(0.01, 0.005, "\n".join(lines), fontsize=6, color="0.4", va="bottom")
    return (0.02 + 0.1 * len(lines)) / height_in


def plot_error_cdfs(errors: Mapping[str, object], out_dir: Path) -> list[Path]:
    """One PNG per preset of a ``--save-errors`` document; returns the files written."""
    plt = _pyplot()
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    caption = errors.get("command", "")
    for preset, methods in errors["presets"].items():  # type: ignore[index, union-attr]
        axes_names = next(iter(methods.values()))["axes"]
        panels = ["norm", *axes_names]
        fig, axs = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.3), sharey=True)
        for panel, ax in zip(panels, np.atleast_1d(axs)):
            for method, m in methods.items():
                e = np.asarray(m["errors_m"], dtype=float).reshape(-1, len(axes_names))
                vals = np.linalg.norm(e, axis=1) if panel == "norm" else np.abs(e[:, axes_names.index(panel)])
                x, f = ecdf_over_read(100 * vals, m["tags_read"])
                if x.size == 0:
                    ax.plot([], [], label=f"{method} (0/{m['tags_read']})")
                    continue
                ax.step(
                    np.r_[0.0, x], np.r_[0.0, f], where="post", label=f"{method} ({x.size}/{m['tags_read']})"
                )
            ax.set_xscale("symlog", linthresh=1.0)
            ax.set_xlim(left=0)
            ax.set_ylim(0, 1.02)
            ax.grid(True, which="both", alpha=0.3)
            ax.set_xlabel("error norm (cm)" if panel == "norm" else f"|error| {panel} (cm)")
        np.atleast_1d(axs)[0].set_ylabel("share of tags read")
        np.atleast_1d(axs)[0].legend(
            loc="upper left", fontsize=8, title="method (located/read)", title_fontsize=8
        )
        fig.suptitle(f"{preset}: per-tag error CDF", fontsize=11)
        fig.tight_layout(rect=(0, _caption(fig, caption), 1, 1))
        path = out_dir / f"error-cdf-{preset}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def plot_reliability(raw: Mapping[str, object], out_dir: Path) -> Path:
    """The reliability diagram of one ``bench_misplacement.py --save-raw`` document."""
    plt = _pyplot()
    out_dir.mkdir(parents=True, exist_ok=True)
    conf = np.asarray(raw["confidence"], dtype=float)
    truly = np.asarray(raw["truly_misplaced"], dtype=bool)
    mean_c, share, count = reliability_bins(conf, truly)
    centres = 0.5 * (RELIABILITY_BINS[1:] + RELIABILITY_BINS[:-1])
    width = np.diff(RELIABILITY_BINS)
    fig, (top, bottom) = plt.subplots(
        2, 1, figsize=(4.6, 4.8), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    top.plot([0, 1], [0, 1], color="0.6", linestyle="--", label="perfectly reliable")
    top.bar(centres, np.nan_to_num(share), width=0.9 * width, alpha=0.35, label="share truly misplaced")
    top.plot(mean_c, share, marker="o", color="C3", label="bin mean confidence vs share")
    for x, s, n, k in zip(centres, share, count, np.rint(np.nan_to_num(share) * count).astype(int)):
        if n:
            top.annotate(
                f"{k}/{n}",
                (x, np.nan_to_num(s)),
                textcoords="offset points",
                xytext=(0, 4),
                ha="center",
                fontsize=7,
            )
    top.set_ylim(0, 1.05)
    top.set_ylabel("share truly misplaced")
    top.legend(loc="upper left", fontsize=7)
    top.set_title(f"misplacement confidence: {raw.get('label', '')}", fontsize=10)
    bottom.bar(centres, count, width=0.9 * width, color="0.5")
    bottom.set_ylabel("items")
    bottom.set_xlabel("confidence = 1 - P(assigned slot)")
    bottom.set_xlim(0, 1)
    fig.tight_layout(rect=(0, _caption(fig, str(raw.get("command", ""))), 1, 1))
    path = out_dir / f"reliability-{raw.get('label', 'misplacement')}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--errors", type=Path, default=None, help=f"default: {DEFAULT_ERRORS.relative_to(REPO)}"
    )
    parser.add_argument("--reliability", type=Path, action="append", default=[], help="repeatable")
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help=f"default: {DEFAULT_OUT.relative_to(REPO)}"
    )
    args = parser.parse_args(argv)
    errors = args.errors or (DEFAULT_ERRORS if not args.reliability else None)
    written: list[Path] = []
    if errors is not None:
        if not errors.is_file():
            parser.error(f"{errors}: no such file; run bench_accuracy.py --save-errors {errors} first")
        written += plot_error_cdfs(json.loads(errors.read_text()), args.out)
    for path in args.reliability:
        if not path.is_file():
            parser.error(f"{path}: no such file; run bench_misplacement.py --save-raw {path} first")
        written.append(plot_reliability(json.loads(path.read_text()), args.out))
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
