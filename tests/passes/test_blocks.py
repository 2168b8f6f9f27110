"""The read block codec: every bit comes back, at the width each database stores."""

from __future__ import annotations

import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shelfscan.passes.blocks import FIELDS, FLOAT_FIELDS, decode_blocks, encode_blocks


def _columns(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    cols = {
        "seq": np.sort(rng.choice(10 * n + 10, n, replace=False)).astype(np.int64),
        "t_s": 1_765_584_000.0 + np.sort(rng.uniform(0, 100, n)),
        "antenna_port": rng.integers(1, 5, n),
        "reader_code": rng.integers(-1, 2, n),
        "frequency_hz": rng.integers(902_750_000, 927_250_000, n),
        "channel_index": rng.integers(-1, 51, n),
    }
    for name in FLOAT_FIELDS:
        values = rng.normal(0, 3, n)
        values[rng.random(n) < 0.2] = np.nan  # unknown
        cols[name] = values
    return cols


def _blocks(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    return np.unique(np.concatenate([[0], rng.integers(1, max(n, 2), k)]))[: max(1, min(k, n))]


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 400), k=st.integers(1, 8), seed=st.integers(0, 2**32 - 1), width=st.sampled_from([4, 8])
)
def test_round_trip_is_exact_at_the_stored_width(n, k, seed, width):
    rng = np.random.default_rng(seed)
    cols = _columns(rng, n)
    starts = _blocks(n, k, rng)
    # every block's seq ascends on its own; the blocks split one sorted run
    payloads = encode_blocks(cols, starts, width)
    counts = np.diff(np.append(starts, n))
    out = decode_blocks(payloads, counts.tolist(), cols["seq"][starts].tolist())
    assert set(out) == set(FIELDS)
    assert np.array_equal(out["seq"], cols["seq"])
    assert np.array_equal(out["t_s"].view(np.int64), cols["t_s"].view(np.int64))  # bit for bit
    for name in ("antenna_port", "reader_code", "channel_index"):
        assert np.array_equal(out[name], cols[name])
    assert np.array_equal(out["frequency_hz"], cols["frequency_hz"].astype(np.float64))
    narrow = np.float32 if width == 4 else np.float64
    for name in FLOAT_FIELDS:
        expected = cols[name].astype(narrow).astype(np.float64)
        assert np.array_equal(out[name], expected, equal_nan=True)
        assert out[name].dtype == np.float64


def test_times_that_cross_the_sign_and_negative_zero_survive():
    # the differences of the bit patterns wrap in 64 bits; the cumulative sum wraps back
    t = np.array([-1e300, -0.0, 0.0, 5e-324, 1e300, np.inf, -np.inf])
    n = len(t)
    cols = {
        "seq": np.arange(n),
        "t_s": t,
        "antenna_port": np.ones(n, int),
        "reader_code": np.full(n, -1),
        "frequency_hz": np.full(n, 915_000_000),
        "channel_index": np.full(n, -1),
        **{name: np.full(n, -0.0) for name in FLOAT_FIELDS},
    }
    out = decode_blocks(encode_blocks(cols, np.array([0]), 4), [n], [0])
    assert np.array_equal(out["t_s"].view(np.int64), t.view(np.int64))
    assert np.signbit(out["phase_rad"]).all()


def test_blocks_of_both_widths_decode_together_in_block_order():
    rng = np.random.default_rng(3)
    a, b = _columns(rng, 30), _columns(rng, 20)
    payloads = encode_blocks(a, np.array([0]), 4) + encode_blocks(b, np.array([0]), 8)
    out = decode_blocks(payloads, [30, 20], [int(a["seq"][0]), int(b["seq"][0])])
    assert np.array_equal(out["seq"], np.concatenate([a["seq"], b["seq"]]))
    expected = np.concatenate([a["rssi_dbm"].astype(np.float32), b["rssi_dbm"]])
    assert np.array_equal(out["rssi_dbm"], expected.astype(np.float64), equal_nan=True)


def test_unknown_format_and_wrong_length_are_errors():
    rng = np.random.default_rng(4)
    cols = _columns(rng, 10)
    (payload,) = encode_blocks(cols, np.array([0]), 4)
    raw = zlib.decompress(payload)
    with pytest.raises(ValueError, match="format 9 is unknown"):
        decode_blocks([zlib.compress(b"\x09" + raw[1:])], [10], [0])
    with pytest.raises(ValueError, match="block of 11 reads"):
        decode_blocks([payload], [11], [0])


def test_reads_out_of_seq_order_are_refused():
    rng = np.random.default_rng(5)
    cols = _columns(rng, 10)
    cols["seq"] = cols["seq"][::-1].copy()
    with pytest.raises(ValueError, match="seq order"):
        encode_blocks(cols, np.array([0]), 4)


def test_nothing_decodes_to_empty_columns():
    out = decode_blocks([], [], [])
    assert set(out) == set(FIELDS) and all(v.size == 0 for v in out.values())
