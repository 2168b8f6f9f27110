"""The misplacement confidence's reliability table pooled over several ``bench_misplacement.py`` runs.

One run's middle bins hold few items (most items end up near 0 or 1), so the table the issue asks
for, at least 20 items per bin, needs more passes than one benchmark run is worth. Each run
stores every read item's ``1 - P(assigned slot)`` and truth with ``--save-raw FILE``; this pools
such files and prints the table, with each bin's mean confidence beside the share truly
misplaced and that share's 90 % interval (Jeffreys: the Beta(k + 1/2, n - k + 1/2) quantiles,
Brown, Cai and DasGupta, *Statistical Science* 16, 2001), so a bin whose share differs from its
confidence only by chance reads as such.

Usage::

    .venv/bin/python tests/benchmarks/bench_misplacement.py --seeds 1-20 --save-raw build/bench/a.json
    .venv/bin/python tests/benchmarks/bench_misplacement.py --seeds 21-40 --save-raw build/bench/b.json
    .venv/bin/python tests/benchmarks/pool_reliability.py build/bench/a.json build/bench/b.json \\
        [--write LABEL]

``--write LABEL`` stores the table in docs/accuracy.md (block ``reliability-LABEL``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy.stats import beta

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _report import replace_block
from accuracy_plots import RELIABILITY_BINS, reliability_bins

#: bins with fewer items than this are marked: the share says little (the issue's threshold)
MIN_ITEMS_PER_BIN = 20


def jeffreys_interval(k: int, n: int, level: float = 0.9) -> tuple[float, float]:
    """The Jeffreys interval of a binomial share ``k / n``; (0, 1) for an empty bin."""
    if n == 0:
        return 0.0, 1.0
    tail = (1.0 - level) / 2.0
    lo = 0.0 if k == 0 else float(beta.ppf(tail, k + 0.5, n - k + 0.5))
    hi = 1.0 if k == n else float(beta.ppf(1.0 - tail, k + 0.5, n - k + 0.5))
    return lo, hi


def load(paths: list[Path]) -> tuple[list[str], np.ndarray, np.ndarray]:
    """The runs' commands, and their items' confidences and truth, concatenated."""
    commands, confidence, truly = [], [], []
    for path in paths:
        try:
            raw = json.loads(path.read_text())
            c, t = raw["confidence"], raw["truly_misplaced"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise SystemExit(f"{path}: not a bench_misplacement.py --save-raw file ({exc})") from exc
        if len(c) != len(t):
            raise SystemExit(f"{path}: {len(c)} confidences for {len(t)} truth flags")
        commands.append(str(raw.get("command", path.name)))
        confidence.extend(float(v) for v in c)
        truly.extend(bool(v) for v in t)
    return commands, np.asarray(confidence, dtype=float), np.asarray(truly, dtype=bool)


def table(commands: list[str], confidence: np.ndarray, truly: np.ndarray) -> str:
    mean_c, share, count = reliability_bins(confidence, truly)
    lines = [
        "Commands (each with `--save-raw FILE`, then `tests/benchmarks/pool_reliability.py FILE ...`):",
        "",
    ]
    lines += [f"- `{c}`" for c in commands]
    lines += [
        "",
        f"{confidence.size} read items pooled, {int(truly.sum())} truly misplaced.",
        "",
        "| 1 - P(assigned) | items | mean confidence | truly misplaced | share | 90 % interval of the share |",
        "|---|---|---|---|---|---|",
    ]
    for b in range(len(RELIABILITY_BINS) - 1):
        n = int(count[b])
        k = int(round(share[b] * n)) if n else 0
        lo, hi = jeffreys_interval(k, n)
        few = " (fewer than 20)" if n < MIN_ITEMS_PER_BIN else ""
        lines.append(
            f"| {RELIABILITY_BINS[b]:.1f}-{RELIABILITY_BINS[b + 1]:.1f} | {n}{few} | "
            + (f"{mean_c[b]:.2f} | {k} | {share[b]:.2f} | {lo:.2f}-{hi:.2f} |" if n else "- | 0 | - | - |")
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("raw", type=Path, nargs="+", help="bench_misplacement.py --save-raw files")
    parser.add_argument("--write", metavar="LABEL", default=None, help="store the table in docs/accuracy.md")
    args = parser.parse_args(argv)
    body = table(*load(args.raw))
    print(body)
    if args.write:
        replace_block("accuracy.md", f"reliability-{args.write}", body)


if __name__ == "__main__":
    main()
