"""The plan of a sharded run on a real database: it never loads the whole pass, yet its calibration
(from reference tags, or self-calibration without them) and its sweeps are those of every read."""

from __future__ import annotations

import json

import numpy as np
import pytest
from shelfscan.db.engine import session_scope
from shelfscan.flows import localize_shards
from shelfscan.flows.localize_shards import plan_data, plan_shards, reference_aisles
from shelfscan.ingest.pipeline import ingest_file
from shelfscan.localize.calibration import CalibrationParams, calibrate, frequency_key_khz
from shelfscan.localize.pass_scan import pass_index, pass_sweeps, scan_pass, self_calibration_tags
from shelfscan.localize.pass_site import PassSite
from shelfscan.localize.prepare import antenna_sweeps, build_pass_data
from shelfscan.passes.models import Pass
from shelfscan.passes.reads import load_reads
from shelfscan.sim import simulate, write_pass
from shelfscan.sites.export import layout_dict
from shelfscan.sites.service import import_layout
from sqlalchemy import select

SMALL_WAREHOUSE = {"n_aisles": 2, "n_bays": 1, "n_levels": 2}


@pytest.fixture(scope="module", params=["reference_tags", "self", "drifting"])
def warehouse_files(request, tmp_path_factory):  # type: ignore[no-untyped-def]
    """The small warehouse as simulated, without its reference tags (self-calibration), and three
    aisles of it with a gyro that drifts metres (the calibration corrects the track)."""
    out = tmp_path_factory.mktemp(f"warehouse-{request.param}")
    if request.param == "drifting":
        sim = simulate("warehouse", 1, n_aisles=3, n_bays=3, n_levels=1, gyro_drift_rad_s=6e-3)
        write_pass(sim, out)
        return out, "reference_tags"
    sim = simulate("warehouse", 3, **SMALL_WAREHOUSE)
    write_pass(sim, out)
    if request.param == "self":
        layout = json.loads((out / "layout.json").read_text())
        assert layout["reference_tags"]
        layout["reference_tags"] = []
        (out / "layout.json").write_text(json.dumps(layout))
    return out, request.param


def _stored(engine, files) -> tuple[int, str]:  # type: ignore[no-untyped-def]
    import_layout(engine, files / "layout.json")
    pass_id = ingest_file(engine, files / "pass.mcap").pass_id
    with session_scope(engine) as session:
        return session.scalar(select(Pass.id).where(Pass.pass_id == pass_id)), pass_id


def _equal(a, b) -> bool:  # type: ignore[no-untyped-def]
    """Equal values, arrays bit for bit (NaN equal to NaN)."""
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")
    return a == b


def _same_sweeps(a, b) -> bool:  # type: ignore[no-untyped-def]
    return len(a) == len(b) and all(
        all(_equal(v, y.__dict__[k]) for k, v in x.__dict__.items()) for x, y in zip(a, b, strict=True)
    )


def test_the_plan_loads_only_the_calibrating_tags_and_gets_every_reads_calibration_and_sweeps(
    engine, warehouse_files, monkeypatch
):  # type: ignore[no-untyped-def]
    files, source = warehouse_files
    pass_pk, pass_id = _stored(engine, files)
    everything = load_reads(engine, pass_pk)
    with session_scope(engine) as session:
        layout = layout_dict(session, epcs=set(everything["epc"].tolist()))
    whole = build_pass_data(pass_id, everything, layout)
    expected = calibrate(whole)
    assert expected.source == source
    # the drifting pass's track is corrected, the others' taken as reported
    assert (expected.track_t_s is not None) == ("drifting" in files.name)

    loaded: list[list[str] | None] = []
    real = localize_shards.load_reads

    def spy(engine_, pk, epcs=None):  # type: ignore[no-untyped-def]
        loaded.append(None if epcs is None else list(epcs))
        return real(engine_, pk, epcs)

    monkeypatch.setattr(localize_shards, "load_reads", spy)
    planned = plan_data(engine, pass_pk, pass_id, None)
    reads_per_epc = planned.reads_per_epc
    # one load, of the reference tags or of the tags self-calibration uses: never the pass
    assert len(loaded) == 1 and loaded[0] is not None
    # self-calibration's step 1 over the whole pass: each tag's distinct (reader, port, kHz) cells
    refs = {r.epc for r in whole.reference_tags}
    cells: dict[str, set] = {}
    for g in whole.groups:
        keys = np.unique(frequency_key_khz(g.frequency_hz)).tolist()
        cells.setdefault(g.epc, set()).update((g.reader_id or "", g.antenna_port, k) for k in keys)
    candidates = {e: c for e, c in cells.items() if e not in refs}
    n_cells = len(set().union(*candidates.values()))
    picked = self_calibration_tags({e: len(c) for e, c in cells.items()}, n_cells, refs, CalibrationParams())
    assert len(picked) == CalibrationParams().self_max_tags
    assert sorted(loaded[0]) == sorted(({e for e in cells if e in refs}) | set(picked))
    assert len(loaded[0]) < len(cells) / 2
    for name in expected.__dataclass_fields__:
        assert _equal(getattr(planned.calibration, name), getattr(expected, name)), name
    assert _same_sweeps(planned.sweeps, whole.sweeps)
    epcs, counts = np.unique(everything["epc"], return_counts=True)
    assert reads_per_epc == dict(zip(epcs.tolist(), counts.tolist(), strict=True))
    # the layout's summary is that of the whole layout
    expected_site = PassSite.of(whole)
    assert planned.site.tag_items == expected_site.tag_items
    assert planned.site.item_slots == expected_site.item_slots
    assert [s.slot_id for s in planned.site.slots] == [s.slot_id for s in expected_site.slots]
    assert all(
        _equal(a.min_m, b.min_m) and _equal(a.max_m, b.max_m)
        for a, b in zip(planned.site.slots, expected_site.slots, strict=True)
    )
    assert [(r.epc, r.position_m.tolist()) for r in planned.site.reference_tags] == [
        (r.epc, r.position_m.tolist()) for r in whole.reference_tags
    ]
    assert plan_shards(planned.site, reads_per_epc, 2000) == plan_shards(expected_site, reads_per_epc, 2000)
    assert reference_aisles(planned.site) == reference_aisles(whole)


def test_sweeps_streamed_in_small_windows_are_those_of_every_read(engine, warehouse_files):  # type: ignore[no-untyped-def]
    files, _ = warehouse_files
    pass_pk, _ = _stored(engine, files)
    whole = antenna_sweeps(load_reads(engine, pass_pk))
    with engine.connect() as connection:
        index = pass_index(connection, pass_pk)
        scan = scan_pass(connection, pass_pk, index, set(), window_reads=997)
        assert len(scan.windows) > 10
        streamed = pass_sweeps(connection, pass_pk, index, scan)
    assert len(whole) > 10 and _same_sweeps(streamed, whole)


def test_self_calibration_tags_rank_by_cells_then_epc_and_ask_for_what_the_pass_has() -> None:
    params = CalibrationParams(self_max_tags=2, self_min_cells=8)
    cells = {"A": 9, "B": 12, "C": 9, "D": 3, "R": 50}
    assert self_calibration_tags(cells, 20, {"R"}, params) == ["B", "A"]
    # a pass with 3 cells in all asks every tag for all 3
    assert self_calibration_tags({"A": 2, "B": 3, "C": 3}, 3, set(), params) == ["B", "C"]
    assert self_calibration_tags({"A": 5}, 20, set(), params) == []
