"""Encoding reads and transforms in bulk gives the bytes ``add_read`` / ``add_transforms`` give."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from shelfscan.formats.mcap_pass import (
    READS_TOPIC,
    TF_TOPIC,
    PassMcapWriter,
    Transform,
    TransformSeries,
    encode_reads,
    encode_transforms,
    to_ns,
    to_ns_array,
)

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


def _one_by_one(**columns) -> list[bytes]:  # type: ignore[no-untyped-def]
    """What add_read writes for each read, taken from a writer whose JSON encoding is watched."""
    out = []
    writer = PassMcapWriter(io.BytesIO())
    writer._add = lambda topic, message, t_s, log_t_s, t_ns=None: out.append(  # type: ignore[method-assign]
        json.dumps(message, separators=(",", ":")).encode()
    )
    n = len(columns["t_s"])
    for i in range(n):
        writer.add_read(**{k: (v[i] if v is not None else None) for k, v in columns.items()})
    return out


@settings(max_examples=60, deadline=None)
@given(
    t_s=hnp.arrays(np.float64, 5, elements=st.floats(0, 4e9)),
    phase=hnp.arrays(np.float64, 5, elements=finite),
    rssi=hnp.arrays(np.float64, 5, elements=st.sampled_from([-60.5, -0.0, 0.0, 1e-7, 3e16])),
    port=hnp.arrays(np.int64, 5, elements=st.integers(1, 64)),
    optional=st.booleans(),
)
def test_reads_encode_as_add_read_writes_them(t_s, phase, rssi, port, optional) -> None:  # type: ignore[no-untyped-def]
    epc = np.array(["E2801160600002" + f"{i:010X}" for i in range(5)], dtype=object)
    columns = {
        "t_s": t_s.tolist(),
        "epc": epc.tolist(),
        "antenna_port": port.tolist(),
        "phase_rad": phase.tolist(),
        "rssi_dbm": rssi.tolist(),
        "frequency_hz": (902.75e6 + 0.5e6 * port).tolist(),
        "reader_id": ["r-1", 'odd "id"', "r-1", "r\\2", "ü"] if optional else None,
        "channel_index": port.tolist() if optional else None,
        "doppler_hz": phase.tolist() if optional else None,
    }
    want = _one_by_one(**columns)
    got = encode_reads(
        to_ns_array(t_s),
        epc,
        port,
        phase,
        rssi,
        columns["frequency_hz"],
        reader_id=columns["reader_id"],
        channel_index=columns["channel_index"],
        doppler_hz=columns["doppler_hz"],
    )
    assert got == want


def test_repeated_values_are_formatted_as_each_would_be() -> None:
    # few distinct values take the formatting-once path; -0.0 and 0.0 stay apart
    phase = np.tile([0.0, -0.0, 2 * np.pi / 4096, 3.0], 50)
    n = phase.shape[0]
    t_s = 1765584000.0 + np.arange(n) * 0.01
    got = encode_reads(to_ns_array(t_s), ["AB"] * n, np.ones(n, int), phase, phase, phase)
    want = _one_by_one(
        t_s=t_s.tolist(),
        epc=["AB"] * n,
        antenna_port=[1] * n,
        phase_rad=phase.tolist(),
        rssi_dbm=phase.tolist(),
        frequency_hz=phase.tolist(),
    )
    assert got == want
    assert b'"phase_rad":-0.0' in got[1]


@settings(max_examples=200, deadline=None)
@given(t_s=st.floats(0, 4e9))
def test_times_round_as_to_ns_rounds_them(t_s: float) -> None:
    assert to_ns_array(np.array([t_s]))[0] == to_ns(t_s)


def test_a_time_at_the_rounding_edge_carries_into_the_second() -> None:
    t_s = 1.0 - 1e-10  # nsec rounds to 10^9
    assert to_ns_array(np.array([t_s]))[0] == to_ns(t_s) == 10**9


@pytest.mark.parametrize("field", ["phase_rad", "rssi_dbm", "frequency_hz"])
def test_a_value_json_cannot_hold_is_refused_naming_its_field(field: str) -> None:
    values = {"phase_rad": [1.0], "rssi_dbm": [-60.0], "frequency_hz": [9e8]}
    values[field] = [float("nan")]
    with pytest.raises(ValueError, match=field):
        encode_reads(np.array([1]), ["AB"], np.array([1]), **{k: np.array(v) for k, v in values.items()})
    with pytest.raises(ValueError, match="epc"):
        encode_reads(np.array([1]), [None], np.array([1]), np.array([1.0]), np.array([1.0]), np.array([1.0]))


def test_transforms_encode_as_add_transforms_writes_them() -> None:
    rng = np.random.default_rng(4)
    n = 30
    t_s = 1765584000.0 + np.cumsum(rng.random(n))
    xyz, lift = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    series = [
        TransformSeries("map", "base_link", xyz, q),
        TransformSeries("base_link", "lift", lift, np.tile([0.0, 0, 0, 1], (n, 1))),
    ]
    got = encode_transforms(to_ns_array(t_s), series)
    want = []
    writer = PassMcapWriter(io.BytesIO())
    writer._add = lambda topic, message, t_s, log_t_s, t_ns=None: want.append(  # type: ignore[method-assign]
        json.dumps(message, separators=(",", ":")).encode()
    )
    for i in range(n):
        writer.add_transforms(
            [
                Transform(float(t_s[i]), "map", "base_link", tuple(xyz[i]), tuple(q[i])),
                Transform(float(t_s[i]), "base_link", "lift", tuple(lift[i])),
            ]
        )
    assert got == want


def test_encoded_messages_make_the_file_adding_them_one_by_one_makes() -> None:
    rng = np.random.default_rng(5)
    n = 3000
    t_s = 1765584000.0 + np.sort(rng.random(n)) * 100
    is_tf = rng.random(n) < 0.2
    epc = [f"E2{int(k):022X}" for k in rng.integers(0, 50, n)]
    port = rng.integers(1, 3, n)
    phase = rng.integers(0, 4096, n) * (2 * np.pi / 4096)
    rssi = np.round(rng.normal(-60, 4, n) * 2) / 2
    xyz, q = rng.normal(size=(n, 3)), np.tile([0.0, 0.0, 0.6, 0.8], (n, 1))

    one, bulk = io.BytesIO(), io.BytesIO()
    with PassMcapWriter(one, chunk_size=10_000) as writer:
        writer.add_metadata("shelfscan.pass", {"pass_id": "P"})
        for i in range(n):
            if is_tf[i]:
                writer.add_transforms(
                    [Transform(float(t_s[i]), "map", "base_link", tuple(xyz[i]), tuple(q[i]))]
                )
            else:
                writer.add_read(
                    t_s=float(t_s[i]),
                    epc=epc[i],
                    antenna_port=int(port[i]),
                    phase_rad=float(phase[i]),
                    rssi_dbm=float(rssi[i]),
                    frequency_hz=915e6,
                )
    t_ns = to_ns_array(t_s)
    reads = encode_reads(t_ns, epc, port, phase, rssi, np.full(n, 915e6))
    tfs = encode_transforms(t_ns, [TransformSeries("map", "base_link", xyz, q)])
    data = [tfs[i] if is_tf[i] else reads[i] for i in range(n)]
    with PassMcapWriter(bulk, chunk_size=10_000) as writer:
        writer.add_metadata("shelfscan.pass", {"pass_id": "P"})
        for lo in range(0, n, 700):
            sl = slice(lo, lo + 700)
            writer.add_encoded((READS_TOPIC, TF_TOPIC), is_tf[sl].astype(int), t_ns[sl], data[sl])
    assert bulk.getvalue() == one.getvalue()
