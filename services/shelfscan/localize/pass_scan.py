"""What planning a sharded localization needs from a whole stored pass, read without holding it.

The plan splits a pass into shards, calibrates it once and finds the sweeps of its whole
trajectory; none of that needs every read in memory at once:

- the EPCs and their read counts come from the blocks' keys (:func:`~shelfscan.passes.reads.block_index`),
  no block decoded;
- self-calibration picks its tags by how many distinct cells each read (its step 1): one scan of
  the pass, a tag at a time, keeps that count per tag (:func:`scan_pass`), and only the tags it
  picks are loaded (:func:`self_calibration_tags`), beside the reference tags;
- the sweeps are :func:`~shelfscan.localize.sweep_stream.stream_sweeps` over windows of the pass
  in file order (:func:`pass_sweeps`), with each window's earliest time per antenna from the same scan.

Memory: a window of reads (``STREAM_READS``), a few numbers per tag, the thinned trajectory (about
one read in ten, 32 bytes each) and the reads of the longest straight run.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import numpy as np
from sqlalchemy import Connection

from shelfscan.localize.api import Sweep
from shelfscan.localize.calibration import CalibrationParams, choose_self_calibration_tags, frequency_key_khz
from shelfscan.localize.sweep_stream import Antenna, ReadWindow, stream_sweeps
from shelfscan.passes.reads import BlockIndex, block_index, epc_names, iter_reads, iter_windows

#: Reads per window of the streamed passes (about 15 MB decoded).
STREAM_READS = 100_000
#: Bits of a cell key: carrier kHz (below 2^24 kHz = 16.7 GHz), then the antenna port.
_KHZ_BITS, _PORT_BITS = 24, 16


@dataclass(frozen=True)
class PassIndex:
    """The pass's EPCs (sorted) and their reads, from its blocks' keys."""

    blocks: BlockIndex
    epc_pk: np.ndarray  # distinct, ascending
    epc: list[str]  # per epc_pk
    reads: np.ndarray  # per epc_pk
    #: per epc_pk: its EPC's rank among the pass's EPCs in string order (the read table's order)
    rank: np.ndarray

    def reads_per_epc(self) -> dict[str, int]:
        return dict(zip(self.epc, self.reads.tolist(), strict=True))

    def ranks_of(self, epc_pk: np.ndarray) -> np.ndarray:
        return self.rank[np.searchsorted(self.epc_pk, epc_pk)]


def pass_index(connection: Connection, pass_pk: int) -> PassIndex:
    blocks = block_index(connection, pass_pk)
    pks, reads = blocks.reads_per_epc_pk()
    names = epc_names(connection, pks.tolist())
    epc = [names[int(pk)] for pk in pks]
    rank = np.empty(len(epc), dtype=np.int64)
    rank[sorted(range(len(epc)), key=epc.__getitem__)] = np.arange(len(epc))
    return PassIndex(blocks, pks, epc, reads, rank)


@dataclass(frozen=True)
class PassScan:
    """One scan of a pass: per tag the distinct cells it read, and per window the earliest read of each antenna."""

    #: distinct (reader, antenna, carrier) cells each EPC read
    cells_per_epc: dict[str, int]
    #: distinct cells of every EPC but ``reference_epcs``
    cells: int
    windows: list[tuple[int, int | None]]
    earliest: dict[Antenna, np.ndarray]


def _readers(names: list[str], codes: np.ndarray, known: dict[str, int]) -> np.ndarray:
    """Pass-wide reader numbers of a chunk's block reader codes (-1, none, is the reader "")."""
    for name in ["", *names]:
        known.setdefault(name, len(known))
    lookup = np.asarray([known[n] for n in names] + [known[""]], dtype=np.int64)
    return lookup[codes]


def scan_pass(
    connection: Connection,
    pass_pk: int,
    index: PassIndex,
    reference_epcs: set[str],
    window_reads: int = STREAM_READS,
) -> PassScan:
    """Read the pass once, a tag at a time (blocks in key order), keeping only per-tag cell counts
    and per-window earliest times."""
    windows = index.blocks.windows(window_reads)
    readers: dict[str, int] = {}
    earliest: dict[tuple[int, int], np.ndarray] = {}
    cell_counts: dict[int, int] = {}
    cells_seen: list[np.ndarray] = []
    pending = np.zeros((0, 2), dtype=np.int64)  # (epc_pk, cell) pairs of a tag that may go on
    reference_pks = {
        pk for pk, e in zip(index.epc_pk.tolist(), index.epc, strict=True) if e in reference_epcs
    }
    for raw, names in iter_reads(connection, pass_pk):
        reader = _readers(names, raw["reader_code"], readers)
        port = raw["antenna_port"]
        khz = frequency_key_khz(raw["frequency_hz"])
        if khz.size and (
            khz.min() < 0 or khz.max() >= 1 << _KHZ_BITS or port.min() < 0 or port.max() >= 1 << _PORT_BITS
        ):
            raise ValueError("a read's carrier or antenna port is beyond the cell key's range")
        cell = (reader << (_KHZ_BITS + _PORT_BITS)) | (port << _KHZ_BITS) | khz
        pairs = np.unique(np.vstack([pending, np.column_stack([raw["epc_pk"], cell])]), axis=0)
        last = pairs[-1, 0]
        done, pending = pairs[pairs[:, 0] != last], pairs[pairs[:, 0] == last]
        _count(done, cell_counts, reference_pks, cells_seen)
        window = index.blocks.window_of(raw["block_first_seq"], windows)
        antenna = reader * (1 << _PORT_BITS) + port
        for a in np.unique(antenna).tolist():
            mine = antenna == a
            times = earliest.setdefault(
                (a >> _PORT_BITS, a & ((1 << _PORT_BITS) - 1)), np.full(len(windows), np.inf)
            )
            np.minimum.at(times, window[mine], raw["t_s"][mine])
    _count(pending, cell_counts, reference_pks, cells_seen)
    name_of = dict(zip(index.epc_pk.tolist(), index.epc, strict=True))
    reader_name = {n: name for name, n in readers.items()}
    return PassScan(
        cells_per_epc={name_of[pk]: n for pk, n in cell_counts.items()},
        cells=int(np.unique(np.concatenate(cells_seen)).size) if cells_seen else 0,
        windows=windows,
        earliest={(reader_name[r], p): t for (r, p), t in earliest.items()},
    )


def _count(
    pairs: np.ndarray, counts: dict[int, int], reference_pks: set[int], cells: list[np.ndarray]
) -> None:
    """Add whole tags' distinct (epc_pk, cell) pairs to the per-tag counts and the cell set."""
    if pairs.size == 0:
        return
    pks, n = np.unique(pairs[:, 0], return_counts=True)
    counts.update(zip(pks.tolist(), n.tolist(), strict=True))
    not_reference = ~np.isin(pairs[:, 0], list(reference_pks))
    cells.append(np.unique(pairs[not_reference, 1]))
    if len(cells) > 64:  # the union stays as small as the pass's cells
        cells[:] = [np.unique(np.concatenate(cells))]


def self_calibration_tags(
    cells_per_epc: Mapping[str, int], cells: int, reference_epcs: set[str], params: CalibrationParams
) -> list[str]:
    """The tags self-calibration would pick from the whole pass (its step 1): at most
    ``self_max_tags`` of those that read the most distinct cells, at least ``self_min_cells``
    (or every cell the pass has, when it has fewer), ties by EPC. Given those tags' reads (and
    the reference tags'), :func:`~shelfscan.localize.calibration.calibrate` returns what it
    returns given every read of the pass: it picks the same tags among them (their counts and
    order are the same, and each has at least the cells it asks for) and reads no other tag."""
    candidates = {e: n for e, n in cells_per_epc.items() if e not in reference_epcs and n > 0}
    return choose_self_calibration_tags(candidates, cells, params)


def read_windows(
    connection: Connection, pass_pk: int, index: PassIndex, scan: PassScan
) -> Iterator[ReadWindow]:
    """The pass's reads as :class:`ReadWindow` s, a window of ``scan.windows`` at a time; equal times
    tie as in the read table (by EPC, then file order)."""
    for raw, names in iter_windows(connection, pass_pk, index.blocks, scan.windows):
        if not raw:
            empty = np.zeros(0)
            yield ReadWindow(
                np.zeros(0, object),
                np.zeros(0, np.int64),
                empty,
                np.zeros(0, np.int64),
                np.zeros((0, 3)),
                np.zeros((0, 3)),
            )
            continue
        reader = np.asarray([*names, ""], dtype=object)[raw["reader_code"]]
        yield ReadWindow(
            reader=reader,
            port=raw["antenna_port"],
            t_s=raw["t_s"],
            tie=(index.ranks_of(raw["epc_pk"]) << 32) | raw["seq"],
            xyz_m=np.column_stack([raw["antenna_x_m"], raw["antenna_y_m"], raw["antenna_z_m"]]),
            boresight=np.column_stack([raw["boresight_x"], raw["boresight_y"], raw["boresight_z"]]),
        )


def pass_sweeps(connection: Connection, pass_pk: int, index: PassIndex, scan: PassScan) -> tuple[Sweep, ...]:
    """:func:`~shelfscan.localize.prepare.antenna_sweeps` of the whole stored pass, streamed."""
    if (
        index.blocks.first_seq.size
        and int(index.blocks.first_seq.max() + index.blocks.n_reads.max()) >= 1 << 32
    ):
        raise ValueError("a pass of 2^32 reads or more is beyond the sweeps' order key")
    return stream_sweeps(lambda: read_windows(connection, pass_pk, index, scan), scan.earliest)
