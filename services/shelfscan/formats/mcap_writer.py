"""A fast MCAP writer: the record layer, with messages added one at a time or a batch at a time.

Why not ``mcap.writer.Writer`` alone: it spends several microseconds of Python on every message (a
``Message`` dataclass, six ``struct.pack`` calls and two seeks into a ``BytesIO``, a tuple appended
to the message index), some 80 s of CPU for the 1.2e7 messages of a simulated warehouse night. This
writer produces the *same file*: the same records in the same order, the same chunking rule (a chunk
is closed as soon as its records exceed ``chunk_size``), the same compression call, the same
summary section. A file written through it is byte for byte the one ``mcap.writer.Writer`` writes
for the same calls (``tests/formats/test_mcap_writer.py`` holds that), so every MCAP reader reads
it as before. Every record except messages and message indexes is still serialized by the ``mcap``
library's own record classes; message records and their index entries are packed with numpy, a
batch at a time (:meth:`McapWriter.add_messages`).

Layout (MCAP specification, https://mcap.dev/spec): magic, Header; Schema and Channel records go
into the open chunk when registered; Metadata records are written between chunks; each Chunk is
followed by one MessageIndex per channel that has messages in it; then DataEnd, the summary
(schemas, channels, statistics, chunk indexes, attachment and metadata indexes, summary offsets),
Footer, magic.
"""

from __future__ import annotations

import io
import struct
import zlib
from array import array
from collections.abc import Sequence
from typing import IO

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC, CompressionType

#: A message record's fixed part: opcode, record length, channel id, sequence, log and publish time.
_MESSAGE_HEAD = np.dtype(
    [
        ("opcode", "u1"),
        ("length", "<u8"),
        ("channel_id", "<u2"),
        ("sequence", "<u4"),
        ("log_time", "<u8"),
        ("publish_time", "<u8"),
    ]
)
_HEAD_SIZE = _MESSAGE_HEAD.itemsize  # 31: numpy packs a structured dtype unless told to align
_HEAD = struct.Struct("<BQHIQQ")
_INDEX_HEAD = struct.Struct("<BQHI")


class _ChannelIndex:
    """One channel's message index entries in the open chunk: (log time, offset in the chunk)."""

    __slots__ = ("log_time", "offset")

    def __init__(self) -> None:
        self.log_time = array("Q")
        self.offset = array("Q")

    def record(self, channel_id: int) -> bytes:
        pairs = np.empty((len(self.log_time), 2), dtype="<u8")
        pairs[:, 0] = np.frombuffer(self.log_time, dtype=np.uint64)
        pairs[:, 1] = np.frombuffer(self.offset, dtype=np.uint64)
        body = pairs.tobytes()
        return _INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 2 + 4 + len(body), channel_id, len(body)) + body


class McapWriter:
    """Writes one MCAP file to ``stream`` (a binary file object; it is not closed here)."""

    def __init__(
        self,
        stream: IO[bytes],
        *,
        chunk_size: int = 1 << 20,
        compression: CompressionType = CompressionType.ZSTD,
        profile: str = "",
        library: str = "",
    ) -> None:
        if compression == CompressionType.LZ4:
            import lz4.frame  # noqa: F401  (optional, as in the mcap library: fail now, not at the first chunk)
        # an unbuffered stream may write short: buffer it, as mcap.writer.Writer does
        self._stream: IO[bytes] = io.BufferedWriter(stream) if isinstance(stream, io.RawIOBase) else stream
        self._chunk_size = int(chunk_size)
        self._compression = compression
        self._offset = 0
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._message_counts: dict[int, int] = {}
        self._message_count = 0
        self._start_time = 0
        self._end_time = 0
        self._metadata_count = 0
        self._reset_chunk()
        self._write(MCAP0_MAGIC)
        self._write_record(Header(profile, library))

    # -- the open chunk ------------------------------------------------------------------------

    def _reset_chunk(self) -> None:
        self._parts: list[bytes] = []
        self._chunk_length = 0
        self._chunk_messages = 0
        self._chunk_start = 0
        self._chunk_end = 0
        self._index: dict[int, _ChannelIndex] = {}

    def _append(self, data: bytes) -> None:
        self._parts.append(data)
        self._chunk_length += len(data)

    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._offset += len(data)

    def _write_record(self, record: object) -> int:
        builder = RecordBuilder()
        record.write(builder)  # type: ignore[attr-defined]
        data = builder.end()
        self._write(data)
        return len(data)

    def _record_bytes(self, record: object) -> bytes:
        builder = RecordBuilder()
        record.write(builder)  # type: ignore[attr-defined]
        return builder.end()

    def _maybe_close_chunk(self) -> None:
        if self._chunk_length > self._chunk_size:
            self._close_chunk()

    def _close_chunk(self) -> None:
        if self._chunk_messages == 0:
            return
        chunk_data = b"".join(self._parts)
        if self._compression == CompressionType.ZSTD:
            compression, compressed = "zstd", zstandard.compress(chunk_data)
        elif self._compression == CompressionType.LZ4:
            import lz4.frame

            compression, compressed = "lz4", lz4.frame.compress(chunk_data)
        else:
            compression, compressed = "", chunk_data
        chunk = Chunk(
            compression=compression,
            data=compressed,
            message_start_time=self._chunk_start,
            message_end_time=self._chunk_end,
            uncompressed_crc=zlib.crc32(chunk_data),
            uncompressed_size=len(chunk_data),
        )
        chunk_start_offset = self._offset
        chunk_length = self._write_record(chunk)
        index_start = self._offset
        offsets: dict[int, int] = {}
        index_length = 0
        for channel_id, entries in self._index.items():
            offsets[channel_id] = index_start + index_length
            record = entries.record(channel_id)
            self._write(record)
            index_length += len(record)
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=self._chunk_start,
                message_end_time=self._chunk_end,
                chunk_start_offset=chunk_start_offset,
                chunk_length=chunk_length,
                message_index_offsets=offsets,
                message_index_length=index_length,
                compression=compression,
                compressed_size=len(compressed),
                uncompressed_size=len(chunk_data),
            )
        )
        self._reset_chunk()

    # -- records -------------------------------------------------------------------------------

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema_id = len(self._schemas) + 1
        schema = Schema(id=schema_id, data=data, encoding=encoding, name=name)
        self._schemas[schema_id] = schema
        self._append(self._record_bytes(schema))
        self._maybe_close_chunk()
        return schema_id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str] | None = None
    ) -> int:
        channel_id = len(self._channels) + 1
        channel = Channel(
            id=channel_id,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata or {}),
        )
        self._channels[channel_id] = channel
        self._append(self._record_bytes(channel))
        self._maybe_close_chunk()
        return channel_id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A Metadata record, written at once (between chunks, as ``mcap.writer.Writer`` does)."""
        offset = self._offset
        length = self._write_record(Metadata(name=name, metadata=data))
        self._metadata_count += 1
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))

    def _count(self, channel_id: int, n: int, min_log: int, max_log: int) -> None:
        self._start_time = min_log if self._message_count == 0 else min(self._start_time, min_log)
        self._end_time = max(self._end_time, max_log)
        self._message_counts[channel_id] = self._message_counts.get(channel_id, 0) + n
        self._message_count += n

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> None:
        """One message (the same as :meth:`add_messages` with one of each)."""
        self._count(channel_id, 1, log_time, log_time)
        self._chunk_start = log_time if self._chunk_messages == 0 else min(self._chunk_start, log_time)
        self._chunk_end = max(self._chunk_end, log_time)
        entries = self._index.get(channel_id)
        if entries is None:
            entries = self._index[channel_id] = _ChannelIndex()
        entries.log_time.append(log_time)
        entries.offset.append(self._chunk_length)
        self._chunk_messages += 1
        self._append(_HEAD.pack(Opcode.MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time))
        self._append(data)
        self._maybe_close_chunk()

    def add_messages(
        self,
        channel_id: np.ndarray,
        log_time: np.ndarray,
        publish_time: np.ndarray,
        sequence: np.ndarray,
        data: Sequence[bytes],
    ) -> None:
        """Messages in file order: ``data[i]`` on channel ``channel_id[i]`` (arrays of one length).

        The file is what ``add_message`` called once per message would write; the cost per message
        is a few numpy element operations and one slice of bytes.
        """
        n = len(data)
        if n == 0:
            return
        channel_id = np.asarray(channel_id, dtype=np.uint16)
        log_time = np.asarray(log_time, dtype=np.uint64)
        publish_time = np.asarray(publish_time, dtype=np.uint64)
        sequence = np.asarray(sequence, dtype=np.uint32)
        if not (channel_id.shape == log_time.shape == publish_time.shape == sequence.shape == (n,)):
            raise ValueError(
                "add_messages: channel_id, log_time, publish_time, sequence and data differ in length"
            )
        record_length = np.fromiter(map(len, data), dtype=np.int64, count=n) + _HEAD_SIZE
        # end[i]: bytes of records 0..i of this batch
        end = np.cumsum(record_length)
        lo = 0
        while lo < n:
            base = int(end[lo - 1]) if lo else 0
            # the chunk closes after the first message that takes it past chunk_size
            hi = int(np.searchsorted(end, self._chunk_size - self._chunk_length + base, side="right")) + 1
            close = hi <= n
            hi = min(hi, n)
            self._append_batch(
                channel_id[lo:hi],
                log_time[lo:hi],
                publish_time[lo:hi],
                sequence[lo:hi],
                data[lo:hi],
                record_length[lo:hi],
            )
            if close:
                self._close_chunk()
            lo = hi

    def _append_batch(
        self,
        channel_id: np.ndarray,
        log_time: np.ndarray,
        publish_time: np.ndarray,
        sequence: np.ndarray,
        data: Sequence[bytes],
        record_length: np.ndarray,
    ) -> None:
        m = len(data)
        head = np.empty(m, dtype=_MESSAGE_HEAD)
        head["opcode"] = Opcode.MESSAGE
        head["length"] = record_length - 9
        head["channel_id"] = channel_id
        head["sequence"] = sequence
        head["log_time"] = log_time
        head["publish_time"] = publish_time
        start = self._chunk_length + np.cumsum(record_length) - record_length
        heads = head.tobytes()
        parts: list[bytes] = [b""] * (2 * m)
        parts[0::2] = [heads[i : i + _HEAD_SIZE] for i in range(0, m * _HEAD_SIZE, _HEAD_SIZE)]
        parts[1::2] = data
        self._append(b"".join(parts))
        # statistics and the chunk's time span, as per-message updates would leave them
        min_log, max_log = int(log_time.min()), int(log_time.max())
        self._chunk_start = min_log if self._chunk_messages == 0 else min(self._chunk_start, min_log)
        self._chunk_end = max(self._chunk_end, max_log)
        self._chunk_messages += m
        ids, first = np.unique(channel_id, return_index=True)
        for k in np.argsort(first, kind="stable"):  # channels in order of their first message
            cid = int(ids[k])
            sel = channel_id == cid
            entries = self._index.get(cid)
            if entries is None:
                entries = self._index[cid] = _ChannelIndex()
            entries.log_time.frombytes(log_time[sel].astype(np.uint64).tobytes())
            entries.offset.frombytes(start[sel].astype(np.uint64).tobytes())
            sel_log = log_time[sel]
            self._count(cid, int(sel.sum()), int(sel_log.min()), int(sel_log.max()))

    # -- the end -------------------------------------------------------------------------------

    def flush(self) -> None:
        """Close the open chunk (if it holds messages) and flush the stream."""
        self._close_chunk()
        self._stream.flush()

    def finish(self) -> None:
        """The last chunk, DataEnd, the summary section and the footer. The stream stays open."""
        self._close_chunk()
        self._write_record(DataEnd(0))
        summary_start = self._offset
        summary = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records: Sequence[object]) -> None:
            start = summary.count
            for record in records:
                record.write(summary)  # type: ignore[attr-defined]
            offsets.append(SummaryOffset(opcode, summary_start + start, summary.count - start))

        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, list(self._channels.values()))
        group(
            Opcode.STATISTICS,
            [
                Statistics(
                    attachment_count=0,
                    channel_count=len(self._channels),
                    channel_message_counts=self._message_counts,
                    chunk_count=len(self._chunk_indexes),
                    message_count=self._message_count,
                    message_end_time=self._end_time,
                    message_start_time=self._start_time,
                    metadata_count=self._metadata_count,
                    schema_count=len(self._schemas),
                )
            ],
        )
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        summary_data = summary.end()
        crc = zlib.crc32(summary_data)
        crc = zlib.crc32(
            struct.pack(
                "<BQQQ",
                Opcode.FOOTER,
                8 + 8 + 4,
                summary_start if summary_data else 0,
                summary_offset_start,
            ),
            crc,
        )
        self._write(summary_data)
        self._write_record(
            Footer(
                summary_start=summary_start if summary_data else 0,
                summary_offset_start=summary_offset_start,
                summary_crc=crc,
            )
        )
        self._write(MCAP0_MAGIC)
        self._stream.flush()
