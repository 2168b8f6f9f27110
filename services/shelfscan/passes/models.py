"""Robot passes and their raw reads.

Raw reads are the bulk of the data (designed for 10^8 of them). They are stored in ``read_blocks``:
one row per (pass, EPC, ingest chunk) holding that tag's reads of the chunk as one compressed
column block (the codec and its byte layout: :mod:`shelfscan.passes.blocks`). A row carries the
keys once for all its reads, so a read costs about 30 bytes on PostgreSQL where a row per read
cost 148 (docs/benchmarks.md, storage). EPCs are interned through ``epcs`` (a 4-byte key).

The primary key ``(pass_pk, epc_pk, first_seq)`` serves both questions the loaders ask: "all
reads of one pass" and "the reads of these EPCs in one pass" (a shard's tags), each an index range
scan; the blocks of one tag come back in file order by ``first_seq`` and each block keeps its
reads' ``seq``, so equal timestamps keep their order. ``readers`` is NULL unless the robot named
its reader(s): then a JSON list the block's ``reader_code`` values index. ``data`` is stored by
PostgreSQL without its own compression (``STORAGE EXTERNAL``): it is zlib already.

``read_blocks`` has no foreign keys. Ingestion is the only writer and takes both keys from rows it
holds in the same transaction, and ``epcs`` rows are never deleted; deleting a pass still deletes
its reads, through the ``trg_passes_delete_reads`` trigger (created in 0001, pointed at
``read_blocks`` by 0010). The trigger rather than ``ON DELETE CASCADE``: SQLite's batch migrations
rebuild a table by dropping it, and with foreign keys on that drop runs the cascade (and not
triggers), so a later migration of ``passes`` would silently delete every read. (Row per read, the
per-row foreign-key checks also cost two thirds of a bulk ``COPY``: 21.7 s against 7.1 s for 10^6
rows, 2026-12-13.)
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import BigInteger, Integer, LargeBinary, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from shelfscan.db.base import Base, JsonType, UtcDateTime, utcnow


class Pass(Base):
    __tablename__ = "passes"

    id: Mapped[int] = mapped_column(primary_key=True)
    pass_id: Mapped[str] = mapped_column(String(128), unique=True)
    robot_id: Mapped[str | None] = mapped_column(String(64))
    site_id: Mapped[str | None] = mapped_column(String(64))
    route_id: Mapped[str | None] = mapped_column(String(64))
    started_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
    ended_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
    #: SHA-256 of the ingested file (and of the poses file, when one was given): the idempotence key.
    source_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    source_name: Mapped[str] = mapped_column(String(512))
    source_format: Mapped[str] = mapped_column(String(16))
    reads_stored: Mapped[int] = mapped_column(BigInteger, default=0)
    reads_rejected: Mapped[int] = mapped_column(BigInteger, default=0)
    #: reason -> count of reads that could not be placed.
    rejected_reasons: Mapped[dict] = mapped_column(JsonType, default=dict)
    tags_seen: Mapped[int] = mapped_column(Integer, default=0)
    #: ``stored`` once ingested; ``pruned`` once its raw reads were dropped by retention.
    status: Mapped[str] = mapped_column(String(16), default="stored")
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    reads_pruned_at: Mapped[datetime | None] = mapped_column(UtcDateTime)


class ReadBlock(Base):
    __tablename__ = "read_blocks"

    #: ``passes.id`` (no foreign key: see the module docstring).
    pass_pk: Mapped[int] = mapped_column(Integer, primary_key=True)
    #: ``epcs.id`` (no foreign key: see the module docstring).
    epc_pk: Mapped[int] = mapped_column(Integer, primary_key=True)
    #: ``seq`` (order in the pass, file order) of the block's first read.
    first_seq: Mapped[int] = mapped_column(Integer, primary_key=True)
    n_reads: Mapped[int] = mapped_column(Integer)
    #: JSON list of the reader ids the block's reads name; NULL when none does.
    readers: Mapped[str | None] = mapped_column(Text)
    #: The compressed block (:mod:`shelfscan.passes.blocks`).
    data: Mapped[bytes] = mapped_column(LargeBinary)
