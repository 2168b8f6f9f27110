"""Coverage end to end on a real database: a simulated pass whose robot skips the far bays, the
unread -> missing count over covered passes, and the cross-check that makes a record suspicious."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from shelfscan.config import Settings
from shelfscan.coverage import geometry
from shelfscan.coverage.service import (
    SiteGeometry,
    decide,
    decide_from,
    item_states,
    load_site_geometry,
    pass_coverage,
    store_pass_coverage,
    streamed_inputs,
)
from shelfscan.db.engine import session_scope
from shelfscan.flows.localize_pass import run_localization
from shelfscan.ingest.pipeline import ingest_file
from shelfscan.inventory.queries import missing_items
from shelfscan.passes.models import Pass
from shelfscan.passes.reads import load_reads
from shelfscan.passes.table import make_table
from shelfscan.sim import simulate, write_pass
from shelfscan.sites.service import import_layout
from sqlalchemy import select

#: the robot drives from x = -1.5 m to here instead of 1.5 m past the last bay
TRACK_END_X_M = 3.0


def _slot_centres(layout: dict) -> dict[str, np.ndarray]:
    return {s["slot_id"]: 0.5 * (np.array(s["min_m"]) + np.array(s["max_m"])) for s in layout["slots"]}


def test_a_shortened_track_leaves_the_far_bays_not_covered_and_their_items_never_missing(engine, tmp_path):
    sim = simulate("aisle", 4, n_bays=6, track_end_x_m=TRACK_END_X_M)
    write_pass(sim, tmp_path)
    import_layout(engine, tmp_path / "layout.json")
    ingested = ingest_file(engine, tmp_path / "pass.mcap")
    result = run_localization(engine, ingested.pass_id, "hologram")
    settings = Settings()
    # truth: how far along the aisle the robot really went, and the beam's reach past that point
    reached_x = float(sim.trajectory.true[:, 0].max())
    reach_m = settings.coverage_range_m * np.sin(np.radians(settings.coverage_beam_half_width_deg))
    centres = _slot_centres(sim.layout)
    passed = {s for s, c in centres.items() if c[0] <= reached_x}
    beyond = {s for s, c in centres.items() if c[0] > reached_x + reach_m}
    assert len(passed) == 12 and len(beyond) == 8  # bays 1-3 passed, bays 5-6 out of any beam

    assert result["coverage"]["slots"] == 24
    with session_scope(engine) as session:
        missing = missing_items(session, pass_id=ingested.pass_id)
    covered = 24 - missing["slots_not_covered"]
    assert missing["coverage_known"] and missing["slots_scanned"] == covered
    with session_scope(engine) as session:
        records = {r["slot_id"]: r for r in pass_coverage(session, ingested.pass_id)["records"]}
    assert {s for s in passed if not records[s]["covered"]} == set()
    assert {s for s in beyond if records[s]["covered"]} == set()
    far_items = {i["item_id"] for i in sim.layout["items"] if i["slot_id"] in beyond}
    epcs_read = set(np.unique(sim.reads["epc"]).tolist())
    far_unread = {
        i["item_id"]
        for i in sim.layout["items"]
        if i["slot_id"] in beyond and not any(t["epc"] in epcs_read for t in i["tags"])
    }
    assert far_unread, "some items of the far bays went unread"
    # an unread item of a bay the robot never reached is not covered; a read one is simply read
    assert {m["item_id"] for m in missing["not_covered"]} & far_items == far_unread
    assert not far_items & {m["item_id"] for m in missing["missing"] + missing["unread"]}

    # the same short track a day later: still not covered, still never missing
    shifted = _shifted_csv(tmp_path / "pass.csv", tmp_path / "second.csv", days=1)
    again = ingest_file(engine, shifted, pass_id="SHORT-2")
    with session_scope(engine) as session:
        store_pass_coverage(session, _pk(session, again.pass_id), settings)
        later = missing_items(session, pass_id="SHORT-2")
        now = item_states(session, settings)
    assert far_unread <= {m["item_id"] for m in later["not_covered"]}
    assert not far_items & {m["item_id"] for m in later["missing"] + later["unread"]}
    assert {now[k]["coverage"] for k in now if now[k]["item_id"] in far_unread} <= {"not_covered", "read"}


def _pk(session, pass_id: str) -> int:  # type: ignore[no-untyped-def]
    return session.scalar(select(Pass.id).where(Pass.pass_id == pass_id))


def _shifted_csv(src: Path, dst: Path, *, days: float, drop_epcs: frozenset[str] = frozenset()) -> Path:
    """The pass ``src`` as if recorded ``days`` later, without the reads of ``drop_epcs``."""
    with open(src, newline="") as fin, open(dst, "w", newline="") as fout:
        reader = csv.DictReader(fin)
        writer = csv.DictWriter(fout, fieldnames=reader.fieldnames)  # type: ignore[arg-type]
        writer.writeheader()
        for row in reader:
            if row["epc"].upper() in drop_epcs:
                continue
            row["timestamp_s"] = f"{float(row['timestamp_s']) + days * 86400:.6f}"
            writer.writerow(row)
    return dst


@pytest.mark.parametrize("need", [2])
def test_an_unread_item_in_a_covered_slot_is_unread_then_missing_after_n_covered_passes(
    engine, tmp_path, need, monkeypatch
):
    monkeypatch.setenv("SHELFSCAN_MISSING_AFTER_PASSES", str(need))
    from shelfscan.config import get_settings

    get_settings.cache_clear()
    settings = get_settings()
    sim = simulate("aisle", 6, n_bays=3)
    write_pass(sim, tmp_path, mcap=False)
    import_layout(engine, tmp_path / "layout.json")
    first = ingest_file(engine, tmp_path / "pass.csv", pass_id="FULL-1")
    # an item the first pass read, in the middle of the aisle
    epcs_read = set(np.unique(sim.reads["epc"]).tolist())
    item = next(
        i
        for i in sim.layout["items"]
        if i["slot_id"] == "A01-B02-L2" and len(i["tags"]) == 1 and i["tags"][0]["epc"] in epcs_read
    )
    gone = frozenset(t["epc"].upper() for t in item["tags"])
    states = []
    with session_scope(engine) as session:
        store_pass_coverage(session, _pk(session, first.pass_id), settings)
        states.append(missing_items(session, pass_id="FULL-1"))
    for n in (1, 2):
        path = _shifted_csv(tmp_path / "pass.csv", tmp_path / f"p{n}.csv", days=n, drop_epcs=gone)
        ingested = ingest_file(engine, path, pass_id=f"FULL-{n + 1}")
        with session_scope(engine) as session:
            store_pass_coverage(session, _pk(session, ingested.pass_id), settings)
            states.append(missing_items(session, pass_id=ingested.pass_id))
    with session_scope(engine) as session:
        now = {s["item_id"]: s for s in item_states(session, settings).values()}
        before = {
            s["item_id"]: s for s in item_states(session, settings, window=[_pk(session, "FULL-2")]).values()
        }
    get_settings.cache_clear()

    def ids(answer: dict, key: str) -> set[str]:
        return {m["item_id"] for m in answer[key]}

    target = item["item_id"]
    assert target not in ids(states[0], "unread") | ids(states[0], "missing")
    assert target in ids(states[1], "unread") and target not in ids(states[1], "missing")
    assert next(m for m in states[1]["unread"] if m["item_id"] == target)["unread_passes"] == 1
    assert target in ids(states[2], "missing")
    assert next(m for m in states[2]["missing"] if m["item_id"] == target)["unread_passes"] == need
    assert now[target]["coverage"] == "missing" and now[target]["last_read_pass_id"] == "FULL-1"
    assert before[target]["coverage"] == "unread"
    # no item the third pass read is unread or missing
    assert all(
        now[i]["coverage"] != "missing"
        for i in now
        if i != target and now[i]["last_read_pass_id"] == "FULL-3"
    )


def _site(own: list[list[str]], ref_epcs: list[str], ref_xyz: np.ndarray) -> SiteGeometry:
    lo = np.array([[0.0, 0.9, 0.15], [1.0, 0.9, 0.15], [5.0, 0.9, 0.15]])
    return SiteGeometry(
        slot_pk=np.array([1, 2, 3]),
        slot_id=["S1", "S2", "FAR"],
        min_m=lo,
        max_m=lo + np.array([1.0, 0.5, 0.45]),
        own_epcs=own,
        reference_epc=ref_epcs,
        reference_xyz_m=ref_xyz,
        occluders=geometry.Occluders.none(),
    )


def _reads(epcs: list[str], x_m: np.ndarray) -> dict:
    n = len(epcs)
    return make_table(
        {
            "t_s": np.arange(n, dtype=float),
            "epc": np.array(epcs, dtype=object),
            "antenna_port": np.ones(n, dtype=int),
            "phase_rad": np.zeros(n),
            "rssi_dbm": np.full(n, -60.0),
            "frequency_hz": np.full(n, 915e6),
            "antenna_x_m": x_m,
            "antenna_y_m": np.full(n, 0.25),
            "antenna_z_m": np.full(n, 0.5),
            "boresight_x": np.zeros(n),
            "boresight_y": np.ones(n),
            "boresight_z": np.zeros(n),
        }
    )


def test_a_covered_slot_whose_neighbours_and_reference_tags_were_all_unread_is_suspicious():
    site = _site([["A1"], ["B1", "B2"], ["F1"]], ["R0"], np.array([[1.0, 0.895, 0.2]]))
    x = np.linspace(0.0, 2.0, 50)
    # the antennas went past S1 and S2 reading only a tag somewhere else (an unknown EPC)
    silent = {r["slot_pk"]: r for r in decide(site, _reads(["ZZ"] * 50, x), Settings())}
    assert silent[1]["covered"] and silent[2]["covered"] and not silent[3]["covered"]
    assert silent[1]["suspicious"] and silent[2]["suspicious"] and not silent[3]["suspicious"]
    assert "check the reader" in silent[1]["note"]
    assert silent[1]["reference_tags"] == 1 and silent[1]["neighbour_tags"] == 2
    # the reference tag answered: S1's own item unread is then a plain unread, not a suspicion
    answered = {r["slot_pk"]: r for r in decide(site, _reads(["ZZ"] * 49 + ["R0"], x), Settings())}
    assert answered[1]["covered"] and not answered[1]["suspicious"] and answered[1]["note"] is None
    assert answered[1]["reads_per_tag"] == {"A1": 0} and answered[1]["reference_tags_read"] == 1
    # a tag of FAR read from afar leaves FAR not covered, with a note
    far = {r["slot_pk"]: r for r in decide(site, _reads(["F1"] * 50, x), Settings())}
    assert not far[3]["covered"] and far[3]["tags_read"] == 1 and "not covered" in far[3]["note"]


def test_coverage_from_the_pass_streamed_a_few_blocks_at_a_time_is_that_of_all_its_reads(engine, tmp_path):
    sim = simulate("aisle", 4, n_bays=3)
    write_pass(sim, tmp_path)
    import_layout(engine, tmp_path / "layout.json")
    ingested = ingest_file(engine, tmp_path / "pass.mcap")
    settings = Settings()
    with session_scope(engine) as session:
        pk = _pk(session, ingested.pass_id)
        site = load_site_geometry(session)
        whole = decide(site, load_reads(session, pk), settings)
        poses, boresights, reads_of = streamed_inputs(session, pk, blocks=7)  # many chunks
        streamed = decide_from(site, poses, boresights, reads_of, settings)
        assert sum(reads_of.values()) == ingested.reads_stored
    assert sum(r["covered"] for r in whole) > 0
    assert streamed == whole
