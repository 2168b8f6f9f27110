"""pass.mcap written in bulk is the file the former writer wrote, byte for byte.

The former writer (``mcap_reference``) added one message at a time through ``mcap.writer.Writer``;
the bulk one encodes reads and transforms from columns and packs the records itself.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from shelfscan.sim import simulate
from shelfscan.sim.writer import write_mcap

from tests.sim.mcap_reference import mcap_library_writer, write_mcap_one_by_one


@pytest.mark.parametrize(
    ("preset", "overrides"),
    [("aisle", {"n_bays": 4}), ("3dloc-free", {}), ("warehouse", {"n_aisles": 1, "n_bays": 3})],
)
@pytest.mark.parametrize("slice_reads", [200_000, 997])
def test_bulk_pass_mcap_is_the_former_file(
    preset: str, overrides: dict, slice_reads: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import shelfscan.sim.writer as writer

    monkeypatch.setattr(writer, "_CHUNK", slice_reads)  # 997: many slices, /tf samples at their edges
    sim = simulate(preset, 3, **overrides)
    assert sim.n_reads > 1000
    bulk = write_mcap(sim, tmp_path / "bulk.mcap").read_bytes()
    with mcap_library_writer():
        former = write_mcap_one_by_one(sim, tmp_path / "former.mcap").read_bytes()
    assert bulk == former
    # and the message-at-a-time calls on shelfscan's record writer write it too
    assert write_mcap_one_by_one(sim, tmp_path / "one_by_one.mcap").read_bytes() == bulk
