"""Ingesting one pass file: recognise it, read it a chunk at a time, store it in one transaction.

The steps: hash the file (with the poses file, when given) and answer ``duplicate`` if that content
was ingested before; read the transforms (MCAP); name the pass; then stream the reads through the
checks into ``read_blocks``. Any error rolls the whole transaction back, so a bad file stores nothing.
"""

from __future__ import annotations

import hashlib
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from sqlalchemy import Engine, insert, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from shelfscan.config import get_settings
from shelfscan.errors import ConflictError, InputError
from shelfscan.ingest import csv as csv_source
from shelfscan.ingest import mcap as mcap_source
from shelfscan.ingest import parse_process
from shelfscan.ingest.batch import Batch
from shelfscan.ingest.limits import InputLimits
from shelfscan.ingest.mcap_records import MAGIC as MCAP_MAGIC
from shelfscan.ingest.store import BackgroundWriter, ReadStore
from shelfscan.observability.progress import ProgressBoard
from shelfscan.passes.models import Pass

#: Progress is reported after this many reads or this many seconds, whichever comes first.
PROGRESS_READS = 100_000
MAX_PASS_ID_CHARS = 128
MAX_ROBOT_ID_CHARS = 64


@dataclass
class IngestResult:
    pass_id: str
    reads_stored: int
    reads_rejected: int
    rejected_reasons: dict[str, int] = field(default_factory=dict)
    duplicate: bool = False
    pass_pk: int | None = None

    def as_output(self) -> dict[str, object]:
        """The command's stdout (cli.md)."""
        return {
            "pass_id": self.pass_id,
            "reads_stored": self.reads_stored,
            "reads_rejected": self.reads_rejected,
            "duplicate": self.duplicate,
        }


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            digest.update(block)
    return digest.hexdigest()


def detect_format(path: Path, name: str) -> str:
    """``mcap`` or ``csv`` (gzip or not) from the content, falling back to the name's suffix."""
    with open(path, "rb") as fh:
        head = fh.read(len(MCAP_MAGIC))
    if not head:
        raise InputError(f"{name}: file is empty")
    if head == MCAP_MAGIC:
        return "mcap"
    lowered = name.lower()
    if lowered.endswith(".mcap"):
        raise InputError(f"{name}: not an MCAP file (bad magic bytes at the start)")
    if head[:2] == b"\x1f\x8b" or lowered.endswith((".csv", ".csv.gz")):
        return "csv"
    raise InputError(f"{name}: unknown pass format: expected .mcap, .csv or .csv.gz")


def _stem(name: str) -> str:
    base = Path(name).name
    for suffix in (".csv.gz", ".csv", ".mcap"):
        if base.lower().endswith(suffix):
            return base[: -len(suffix)]
    return Path(base).stem


def _utc(t_s: float | None) -> datetime | None:
    return None if t_s is None else datetime.fromtimestamp(t_s, UTC)


def _check_id(value: str, what: str, limit: int) -> str:
    if not value or len(value) > limit:
        raise InputError(f"{what} {value!r} must be 1 to {limit} characters")
    return value


def _existing(engine: Engine, sha256: str) -> IngestResult | None:
    with Session(engine) as session:
        found = session.scalar(select(Pass).where(Pass.source_sha256 == sha256))
        if found is None:
            return None
        return IngestResult(
            found.pass_id,
            found.reads_stored,
            found.reads_rejected,
            dict(found.rejected_reasons or {}),
            True,
            found.id,
        )


def ingest_file(
    engine: Engine,
    path: Path,
    *,
    pass_id: str | None = None,
    robot_id: str | None = None,
    poses_path: Path | None = None,
    source_name: str | None = None,
    progress: ProgressBoard | None = None,
) -> IngestResult:
    """Store the pass in ``path`` (``.mcap``, ``.csv``, ``.csv.gz``) and return what was stored.

    ``source_name`` is the name used in messages (an upload's original file name); ``progress``
    gets a task counting the reads parsed (of the count in an MCAP's summary, for the ETA). A file whose
    content (with ``poses_path``'s) was ingested before is not stored again: the result is that
    pass's, with ``duplicate=True``. Raises InputError for bad input and ConflictError when
    ``pass_id`` is taken by a different file; in both cases nothing is stored.
    """
    path = Path(path)
    name = source_name or path.name
    if not path.is_file():
        raise InputError(f"{name}: no such file")
    kind = detect_format(path, name)
    poses_name = None
    if poses_path is not None:
        poses_path = Path(poses_path)
        poses_name = poses_path.name
        if kind != "mcap":
            raise InputError(
                f"{name}: --poses applies to MCAP passes; a CSV pass has its antenna positions in map already"
            )
        if not poses_path.is_file():
            raise InputError(f"{poses_name}: no such file")
        if detect_format(poses_path, poses_name) != "mcap":
            raise InputError(f"{poses_name}: the poses file must be an MCAP")
    sha256 = file_sha256(path)
    if poses_path is not None:
        sha256 = hashlib.sha256(f"{sha256}+poses:{file_sha256(poses_path)}".encode()).hexdigest()
    duplicate = _existing(engine, sha256)
    if duplicate is not None:
        return duplicate

    settings = get_settings()
    chunk_reads = settings.ingest_chunk_reads
    limits = InputLimits(
        settings.ingest_max_line_chars, settings.ingest_max_inflated_bytes, settings.ingest_max_record_bytes
    )
    metadata: dict[str, str] = {}
    source: Callable[..., Iterator[Batch]]
    if kind == "mcap":
        transforms = mcap_source.read_transforms(path, name, poses_path, poses_name, limits)
        metadata = transforms.pass_metadata
        source, args = mcap_source.iter_batches, (path, name, transforms, chunk_reads, limits)
    else:
        source, args = csv_source.iter_batches, (path, name, chunk_reads, limits)
    if parse_process.wanted(
        settings.ingest_parse_process, path.stat().st_size, settings.ingest_parse_process_min_bytes
    ):
        batches: Iterator[Batch] = parse_process.batches_in_child(source, args)
    else:
        batches = source(*args)
    pid = _check_id(
        pass_id or metadata.get("pass_id") or f"{_stem(name)}-{sha256[:8]}", "pass_id", MAX_PASS_ID_CHARS
    )
    rid = robot_id or metadata.get("robot_id") or None
    if rid is not None:
        _check_id(rid, "robot_id", MAX_ROBOT_ID_CHARS)
    fmt = "csv.gz" if kind == "csv" and csv_source.is_gzip(path) else kind
    expected = mcap_source.reads_in_summary(path) if kind == "mcap" and progress is not None else None

    try:
        return _store(
            engine,
            batches,
            name=name,
            sha256=sha256,
            pass_id=pid,
            robot_id=rid,
            fmt=fmt,
            metadata=metadata,
            progress=progress,
            expected_reads=expected,
        )
    except IntegrityError:
        # Another ingest of the same file or pass id committed first.
        duplicate = _existing(engine, sha256)
        if duplicate is not None:
            return duplicate
        raise ConflictError(
            f"{name}: pass {pid} already exists (ingested from a different file); choose another --pass-id"
        ) from None
    finally:
        close = getattr(batches, "close", None)
        if close is not None:  # stops a parser process at once when storing failed
            close()


def _store(
    engine: Engine,
    batches: Iterator[Batch],
    *,
    name: str,
    sha256: str,
    pass_id: str,
    robot_id: str | None,
    fmt: str,
    metadata: dict[str, str],
    progress: ProgressBoard | None,
    expected_reads: int | None = None,
) -> IngestResult:
    with engine.begin() as conn:
        taken = conn.execute(select(Pass.source_name).where(Pass.pass_id == pass_id)).first()
        if taken is not None:
            raise ConflictError(
                f"{name}: pass {pass_id} already exists (ingested from {taken[0]}, a different file); choose another --pass-id"
            )
        pass_pk = conn.execute(
            insert(Pass)
            .values(
                pass_id=pass_id,
                robot_id=robot_id,
                site_id=metadata.get("site_id"),
                route_id=metadata.get("route_id"),
                source_sha256=sha256,
                source_name=name[:512],
                source_format=fmt,
                reads_stored=0,
                reads_rejected=0,
                rejected_reasons={},
                tags_seen=0,
                status="stored",
            )
            .returning(Pass.id)
        ).scalar_one()
        store = ReadStore(conn, pass_pk)
        rejected: Counter[str] = Counter()
        stored = 0
        seen = 0
        t_placed: list[float] = []
        t_all: list[float] = []
        started = time.monotonic()
        task = (
            progress.task(name, total=expected_reads, unit="reads", every_n=PROGRESS_READS)
            if progress is not None
            else None
        )
        try:
            with BackgroundWriter(store, threaded=True) as writer:
                for batch in batches:
                    writer.submit(batch)
                    stored += len(batch)
                    rejected.update(batch.rejected)
                    seen = stored + sum(rejected.values())
                    if batch.t_min_s is not None:
                        t_all += [batch.t_min_s, batch.t_max_s]  # type: ignore[list-item]
                    if len(batch):
                        t_s = batch.columns["t_s"]
                        t_placed += [float(t_s.min()), float(t_s.max())]
                    if task is not None:
                        task.update(seen)
        except BaseException:
            if task is not None:
                task.abandon()  # the error message follows; the bar must not stay on screen
            raise
        span = t_placed or t_all
        reasons = dict(sorted(rejected.items()))
        conn.execute(
            update(Pass)
            .where(Pass.id == pass_pk)
            .values(
                reads_stored=stored,
                reads_rejected=sum(reasons.values()),
                rejected_reasons=reasons,
                tags_seen=len(store.epcs_seen),
                started_at=_utc(min(span)) if span else None,
                ended_at=_utc(max(span)) if span else None,
            )
        )
    if task is not None:
        elapsed = time.monotonic() - started
        task.finish(f"{name}: stored {stored:,} reads, rejected {sum(reasons.values()):,} in {elapsed:.1f} s")
    return IngestResult(pass_id, stored, sum(reasons.values()), reasons, False, pass_pk)
