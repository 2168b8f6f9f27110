"""The benchmark plots: the CDF over the tags read, the reliability bins, and PNGs from saved results."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from accuracy_plots import ecdf_over_read, main, reliability_bins

pytest.importorskip("matplotlib")


def test_the_cdf_counts_tags_not_located_as_misses():
    x, f = ecdf_over_read(np.array([0.3, 0.1, 0.2]), n_read=4)
    np.testing.assert_allclose(x, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(f, [0.25, 0.5, 0.75])  # one tag of four never located: tops out at 3/4
    with pytest.raises(ValueError):
        ecdf_over_read(np.ones(5), n_read=4)


def test_reliability_bins_mean_confidence_and_share():
    conf = np.array([0.05, 0.1, 0.5, 0.9, 1.0, 1.0])
    truly = np.array([False, False, True, True, True, False])
    mean_c, share, count = reliability_bins(conf, truly)
    np.testing.assert_array_equal(count, [2, 0, 1, 0, 3])
    np.testing.assert_allclose(mean_c[[0, 2, 4]], [0.075, 0.5, 29 / 30])
    np.testing.assert_allclose(share[[0, 2, 4]], [0.0, 1.0, 2 / 3])
    assert np.isnan(share[1]) and np.isnan(mean_c[3])


def test_pngs_from_saved_results(tmp_path: Path):
    errors = {
        "command": ".venv/bin/python tests/benchmarks/bench_accuracy.py --presets mrl-3d --seeds 1",
        "presets": {
            "mrl-3d": {
                "mrl": {"axes": ["x", "y", "z"], "errors_m": [[0.01, -0.02, 0.005]] * 5, "tags_read": 6},
                "3dloc": {"axes": ["x", "y", "z"], "errors_m": [], "tags_read": 6},
            }
        },
    }
    raw = {
        "command": "bench_misplacement.py",
        "label": "aisle-1-2",
        "confidence": [0.1, 0.95],
        "truly_misplaced": [False, True],
    }
    (tmp_path / "e.json").write_text(json.dumps(errors))
    (tmp_path / "r.json").write_text(json.dumps(raw))
    assert (
        main(
            [
                "--errors",
                str(tmp_path / "e.json"),
                "--reliability",
                str(tmp_path / "r.json"),
                "--out",
                str(tmp_path / "img"),
            ]
        )
        == 0
    )
    for name in ("error-cdf-mrl-3d.png", "reliability-aisle-1-2.png"):
        assert (tmp_path / "img" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
