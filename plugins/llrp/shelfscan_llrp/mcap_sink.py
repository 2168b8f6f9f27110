"""Reads into a pass MCAP that is flushed at least every second.

Built on :class:`shelfscan.formats.mcap_pass.PassMcapWriter` (the one pass writer). Each flush
closes the current chunk and flushes the file, so a crash or power cut loses at most the reads of
the last second; a clean close also writes the summary and index.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

from shelfscan.formats.mcap_pass import PassMcapWriter

from shelfscan_llrp.tagreport import Read


class McapSink:
    def __init__(
        self,
        path: Path,
        *,
        flush_every_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = path
        self.flush_every_s = flush_every_s
        self._clock = clock
        self._writer = PassMcapWriter(path)
        self._last_flush = clock()
        self._unflushed = 0
        self.reads_written = 0

    def add_pass_metadata(self, **fields: str | None) -> None:
        fields.setdefault("started_at", datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"))
        self._writer.add_pass_metadata(**fields)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, data)

    def add(self, read: Read, *, received_t_s: float) -> None:
        self._writer.add_read(**read.as_kwargs(), log_t_s=received_t_s)
        self.reads_written += 1
        self._unflushed += 1

    def maybe_flush(self) -> None:
        """Flush if a second has passed since the last flush (cheap to call often)."""
        if self._clock() - self._last_flush >= self.flush_every_s:
            self.flush()

    def flush(self) -> None:
        if self._unflushed:
            self._writer.flush()
        self._unflushed = 0
        self._last_flush = self._clock()

    def close(self) -> None:
        self._writer.close()
