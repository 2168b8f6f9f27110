"""Writing a pass's reads into ``read_blocks``, inside the caller's one transaction.

Each chunk becomes one block per EPC it read (:mod:`shelfscan.passes.block_store`), so a tag's
reads of a pass are a block per chunk they fall in; the loader concatenates them in ``seq``
order. A writer thread encodes and stores one chunk while the caller parses the next (zlib,
libpq and SQLite release the GIL while they work).
"""

from __future__ import annotations

import queue
import threading
from types import TracebackType

import numpy as np
from sqlalchemy import Connection

from shelfscan.epcs.service import intern_epcs
from shelfscan.ingest.batch import Batch
from shelfscan.passes.block_store import write_blocks


class ReadStore:
    """Appends batches of one pass's reads, numbering them ``seq`` 0, 1, ... in file order."""

    def __init__(self, connection: Connection, pass_pk: int) -> None:
        self.connection = connection
        self.pass_pk = pass_pk
        self.epc_keys: dict[str, int] = {}
        self.epcs_seen: set[int] = set()
        self.stored = 0

    def write(self, batch: Batch) -> None:
        n = len(batch)
        if n == 0:
            return
        new = [e for e in batch.epcs if e not in self.epc_keys]
        if new:
            self.epc_keys.update(intern_epcs(self.connection, new))
        keys = np.fromiter((self.epc_keys[e] for e in batch.epcs), dtype=np.int64, count=len(batch.epcs))
        epc_pk = keys[batch.epc_index]
        self.epcs_seen.update(np.unique(epc_pk).tolist())
        seq = np.arange(self.stored, self.stored + n, dtype=np.int64)
        order = np.argsort(epc_pk, kind="stable")  # seq is ascending already
        c = batch.columns
        values = {
            name: c[name][order]
            for name in (
                "t_s",
                "antenna_port",
                "phase_rad",
                "rssi_dbm",
                "antenna_x_m",
                "antenna_y_m",
                "antenna_z_m",
                "boresight_x",
                "boresight_y",
                "boresight_z",
                "channel_index",
                "doppler_hz",
            )
        }
        values["seq"] = seq[order]
        values["frequency_hz"] = np.rint(c["frequency_hz"][order]).astype(np.int64)
        write_blocks(self.connection, self.pass_pk, epc_pk[order], values, c["reader_id"][order])
        self.stored += n


class BackgroundWriter:
    """Runs ``store.write`` on a thread, so parsing the next chunk overlaps the database's work.

    At most ``depth`` batches wait, which keeps memory bounded by a few chunks. An error on the
    writer thread is raised in the caller at the next ``submit`` or at the end.
    """

    _STOP = object()

    def __init__(self, store: ReadStore, *, threaded: bool, depth: int = 2) -> None:
        self.store = store
        self.threaded = threaded
        self._queue: queue.Queue[object] = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._cancelled = False
        self._thread: threading.Thread | None = None

    def __enter__(self) -> BackgroundWriter:
        if self.threaded:
            self._thread = threading.Thread(target=self._run, name="shelfscan-ingest-writer", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is self._STOP:
                return
            if self._error is None and not self._cancelled:
                try:
                    self.store.write(item)  # type: ignore[arg-type]
                except BaseException as exc:  # re-raised on the caller's thread
                    self._error = exc

    def submit(self, batch: Batch) -> None:
        if self._error is not None:
            raise self._error
        if self._thread is None:
            self.store.write(batch)
        else:
            self._queue.put(batch)

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._thread is not None:
            self._cancelled = exc is not None  # the transaction is rolled back: skip what is queued
            self._queue.put(self._STOP)
            self._thread.join()
        if exc is None and self._error is not None:
            raise self._error
