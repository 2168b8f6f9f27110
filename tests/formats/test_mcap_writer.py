"""The fast MCAP writer writes the file the ``mcap`` library writes, byte for byte.

The same calls go to ``mcap.writer.Writer`` (messages one at a time) and to
:class:`~shelfscan.formats.mcap_writer.McapWriter` (messages one at a time and in batches of
random sizes); the two files must be equal, for chunk sizes small enough that batches straddle
many chunks, with and without compression.
"""

from __future__ import annotations

import io

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from shelfscan.formats.mcap_writer import McapWriter


def _script(seed: int, n: int) -> list[tuple]:
    """A random sequence of writer calls: schemas and channels registered as they are first
    needed, metadata now and then, messages of random sizes and times, a flush now and then."""
    rng = np.random.default_rng(seed)
    calls: list[tuple] = []
    channels = 0
    t = 1_765_584_000_000_000_000
    seq = 0
    while len(calls) < n:
        kind = rng.choice(["message", "batch", "channel", "metadata", "flush"], p=[0.4, 0.35, 0.1, 0.1, 0.05])
        if kind == "channel" or channels == 0:
            calls.append(("schema", f"s{channels}", b'{"type":"object"}' * int(rng.integers(1, 4))))
            channels += 1
            calls.append(("channel", f"/topic/{channels}", channels))
        elif kind == "metadata":
            calls.append(("metadata", f"meta{len(calls)}", {"k": str(rng.integers(1000))}))
        elif kind == "flush":
            calls.append(("flush",))
        else:
            m = 1 if kind == "message" else int(rng.integers(1, 400))
            # log times mostly rising, sometimes out of order (the statistics keep min and max)
            t_ns = t + np.cumsum(rng.integers(-1000, 100_000, m))
            t = int(t_ns.max())
            ids = rng.integers(1, channels + 1, m)
            data = [rng.bytes(int(k)) for k in rng.integers(0, 600, m)]
            calls.append(("messages", ids, t_ns, data, np.arange(seq + 1, seq + 1 + m)))
            seq += m
    return calls


def _with_library(calls: list[tuple], **options) -> bytes:  # type: ignore[no-untyped-def]
    out = io.BytesIO()
    writer = Writer(out, **options)
    writer.start(profile="", library="shelfscan")
    for call in calls:
        if call[0] == "schema":
            writer.register_schema(name=call[1], encoding="jsonschema", data=call[2])
        elif call[0] == "channel":
            writer.register_channel(topic=call[1], message_encoding="json", schema_id=call[2])
        elif call[0] == "metadata":
            writer.add_metadata(call[1], call[2])
        elif call[0] == "flush":
            writer.flush()
        else:
            _, ids, t_ns, data, seqs = call
            for i in range(len(data)):
                writer.add_message(int(ids[i]), int(t_ns[i]), data[i], int(t_ns[i]), int(seqs[i]))
    writer.finish()
    return out.getvalue()


def _with_ours(calls: list[tuple], one_by_one: bool, **options) -> bytes:  # type: ignore[no-untyped-def]
    out = io.BytesIO()
    writer = McapWriter(out, library="shelfscan", **options)
    for call in calls:
        if call[0] == "schema":
            writer.register_schema(call[1], "jsonschema", call[2])
        elif call[0] == "channel":
            writer.register_channel(call[1], "json", call[2])
        elif call[0] == "metadata":
            writer.add_metadata(call[1], call[2])
        elif call[0] == "flush":
            writer.flush()
        elif one_by_one or len(call[3]) == 1:
            _, ids, t_ns, data, seqs = call
            for i in range(len(data)):
                writer.add_message(int(ids[i]), int(t_ns[i]), data[i], int(t_ns[i]), int(seqs[i]))
        else:
            _, ids, t_ns, data, seqs = call
            writer.add_messages(ids, t_ns, t_ns, seqs, data)
    writer.finish()
    return out.getvalue()


@pytest.mark.parametrize("chunk_size", [64, 5000, 1 << 20])
@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.NONE, CompressionType.LZ4])
@pytest.mark.parametrize("seed", [1, 2])
def test_same_bytes_as_the_mcap_library(seed: int, compression: CompressionType, chunk_size: int) -> None:
    calls = _script(seed, 60)
    options = {"compression": compression, "chunk_size": chunk_size}
    want = _with_library(calls, **options)
    assert _with_ours(calls, one_by_one=False, **options) == want
    assert _with_ours(calls, one_by_one=True, **options) == want


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), chunk_size=st.integers(1, 20_000), n=st.integers(1, 40))
def test_same_bytes_for_any_calls_and_chunk_size(seed: int, chunk_size: int, n: int) -> None:
    calls = _script(seed, n)
    want = _with_library(calls, chunk_size=chunk_size)
    assert _with_ours(calls, one_by_one=False, chunk_size=chunk_size) == want


def test_the_library_reads_every_message_back() -> None:
    calls = _script(3, 80)
    data = _with_ours(calls, one_by_one=False, chunk_size=3000)
    want = [(int(i), int(t), d) for c in calls if c[0] == "messages" for i, t, d in zip(c[1], c[2], c[3])]
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    got = [(m.channel_id, m.log_time, m.data) for _, _, m in reader.iter_messages(log_time_order=False)]
    assert got == want
    assert reader.get_summary().statistics.message_count == len(want)


def test_a_batch_with_mismatched_lengths_is_refused() -> None:
    writer = McapWriter(io.BytesIO())
    writer.register_channel("/a", "json", 0)
    with pytest.raises(ValueError, match="differ in length"):
        writer.add_messages(np.array([1, 1]), np.array([1, 2]), np.array([1, 2]), np.array([1]), [b"x", b"y"])


class _ShortWrites(io.RawIOBase):
    """An unbuffered stream that takes at most 1000 bytes a call, as a raw file may."""

    def __init__(self) -> None:
        self.data = bytearray()

    def writable(self) -> bool:
        return True

    def write(self, b) -> int:  # type: ignore[no-untyped-def,override]
        taken = bytes(b[:1000])
        self.data += taken
        return len(taken)


def test_an_unbuffered_stream_that_writes_short_gets_the_whole_file() -> None:
    calls = _script(4, 40)
    raw = _ShortWrites()
    writer = McapWriter(raw, library="shelfscan", chunk_size=5000)
    for call in calls:
        if call[0] == "schema":
            writer.register_schema(call[1], "jsonschema", call[2])
        elif call[0] == "channel":
            writer.register_channel(call[1], "json", call[2])
        elif call[0] == "metadata":
            writer.add_metadata(call[1], call[2])
        elif call[0] == "flush":
            writer.flush()
        else:
            writer.add_messages(call[1], call[2], call[2], call[4], call[3])
    writer.finish()
    assert bytes(raw.data) == _with_library(calls, chunk_size=5000)
