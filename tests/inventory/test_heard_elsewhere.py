"""Items heard too far from their slot to stand in it are left out of the pass's error model fit:
the pure test (heard_from H1, H2), and a simulated aisle's reads on the configured backend."""

from __future__ import annotations

import json
from datetime import UTC, datetime

import numpy as np
import pytest
import shelfscan.inventory.heard_from as heard_from
import shelfscan.inventory.pass_error_models as pass_error_models
import shelfscan.models  # noqa: F401
from shelfscan.db.engine import create, session_scope
from shelfscan.estimates.models import ItemEstimate as EstimateRow
from shelfscan.estimates.service import replace_results
from shelfscan.ingest.pipeline import ingest_file
from shelfscan.inventory.heard_from import heard_elsewhere
from shelfscan.inventory.models import ItemPosition
from shelfscan.inventory.pass_error_models import fit_pass_error_models, load_models
from shelfscan.inventory.positions import refresh_positions
from shelfscan.localize.api import ItemEstimate, TagEstimate
from shelfscan.passes.models import Pass
from shelfscan.sim import simulate, write_pass
from shelfscan.sites.models import Item
from shelfscan.sites.service import import_layout
from sqlalchemy import select

BOX = (np.array([0.0, 1.0, 0.0]), np.array([1.0, 1.5, 0.5]))


def _rows(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``n`` items of one box, heard from the track at y = 0 in front of it, estimated in it."""
    centroid = np.tile([0.5, 0.0, 1.0], (n, 1))
    estimate = np.tile([0.5, 1.2, 0.3], (n, 1))
    return centroid, estimate, np.tile(BOX[0], (n, 1)), np.tile(BOX[1], (n, 1))


def test_an_item_heard_farther_from_its_slot_than_any_estimate_from_its_reads_is_left_out() -> None:
    c, mu, lo, hi = _rows(4)
    c[3] = [6.0, 0.0, 1.0]  # heard 5.5 m along the track from its slot...
    mu[3] = [6.0, 1.2, 0.3]  # ...and placed there
    mu[0] = [0.5, 2.0, 0.3]  # a lost estimate 2 m from where its item was heard sets the reach
    np.testing.assert_array_equal(heard_elsewhere(c, mu, lo, hi), [False, False, False, True])


def test_the_reach_is_the_largest_distance_so_one_wild_estimate_makes_the_test_more_lenient() -> None:
    c, mu, lo, hi = _rows(4)
    c[3], mu[3] = [6.0, 0.0, 1.0], [6.0, 1.2, 0.3]
    mu[0] = [0.5, 7.0, 0.3]  # 7 m from where it was heard: no box is out of reach now
    assert not heard_elsewhere(c, mu, lo, hi).any()


def test_an_item_without_reads_is_never_left_out() -> None:
    c, mu, lo, hi = _rows(3)
    c[2] = np.nan
    mu[2] = [9.0, 1.2, 0.3]
    assert not heard_elsewhere(c, mu, lo, hi).any()
    c[:] = np.nan
    assert not heard_elsewhere(c, mu, lo, hi).any()


@pytest.fixture
def aisle_pass(db_url, tmp_path):  # type: ignore[no-untyped-def]
    """The simulated aisle's real reads with six items misplaced (5 % of them, most metres from
    their slots), and estimates at the items' true places: off by three times their claimed 5 cm,
    a 30 % share lost by about 0.4 m more per axis (a hologram's kind of errors, without running
    one)."""
    sim = simulate("aisle", 5, n_misplaced=6)
    write_pass(sim, tmp_path, mcap=False)
    engine = create(db_url)
    import_layout(engine, tmp_path / "layout.json")
    pass_id = ingest_file(engine, tmp_path / "pass.csv").pass_id
    layout = json.loads((tmp_path / "layout.json").read_text())
    rng = np.random.default_rng(1)
    sigma = np.full(3, 0.05)
    items, tags = [], []
    for item in layout["items"]:
        mu = np.asarray(sim.truth["items"][item["item_id"]]["position_m"]) + rng.normal(size=3) * 3 * sigma
        if rng.uniform() < 0.3:
            mu = mu + rng.normal(size=3) * 0.4
        items.append(ItemEstimate(item["item_id"], mu, sigma.copy(), "fair"))
        tags.extend(TagEstimate(t["epc"], mu, sigma.copy(), "fair") for t in item["tags"])
    with session_scope(engine) as s:
        pass_pk = s.scalar(select(Pass.id).where(Pass.pass_id == pass_id))
        replace_results(
            s, pass_pk=pass_pk, plugin="hologram", plugin_version="1", params_hash="h", items=items, tags=tags
        )
    yield engine, pass_pk, sim.truth, layout
    engine.dispose()


def _fit_and_decide(engine, pass_pk):  # type: ignore[no-untyped-def]
    with session_scope(engine) as s:
        models = fit_pass_error_models(s, pass_pk)
        refresh_positions(s, pass_pk=pass_pk)
        status = dict(
            s.execute(
                select(Item.item_id, ItemPosition.status).join(Item, Item.id == ItemPosition.item_pk)
            ).all()
        )
        stored = load_models(s, [pass_pk])[(pass_pk, "hologram")]
    return models["item"]["hologram"], stored, status


def test_misplaced_items_heard_far_away_are_left_out_of_the_fit_and_flagged(aisle_pass) -> None:  # type: ignore[no-untyped-def]
    engine, pass_pk, truth, layout = aisle_pass
    misplaced = set(truth["misplaced"])
    assert len(misplaced) == 6
    model, stored, status = _fit_and_decide(engine, pass_pk)
    # five of the six stand metres away along the aisle; none of the items in place is left out
    assert model.n_heard_elsewhere == 5
    assert stored.n_heard_elsewhere == 5 and model.as_dict()["items_heard_elsewhere"] == 5
    assert model.n_items == len(layout["items"]) - 5
    # the lost spread along the aisle is the estimates' own, not the moved items' metres
    assert model.outlier_sigma_m[0] <= 0.5
    flagged = {item_id for item_id, s in status.items() if s == "misplaced"}
    assert len(flagged & misplaced) == 5 and flagged <= misplaced


def test_without_leaving_them_out_the_moved_items_teach_the_fit_to_forgive_a_move(
    aisle_pass, monkeypatch
) -> None:  # type: ignore[no-untyped-def]
    engine, pass_pk, truth, _ = aisle_pass
    monkeypatch.setattr(pass_error_models, "heard_elsewhere", lambda c, *_: np.zeros(len(c), dtype=bool))
    model, _, status = _fit_and_decide(engine, pass_pk)
    assert model.n_heard_elsewhere == 0
    assert model.outlier_sigma_m[0] >= 1.5  # metres along the aisle
    flagged = {item_id for item_id, s in status.items() if s == "misplaced"}
    assert len(flagged & set(truth["misplaced"])) <= 2


def test_positions_read_where_an_item_was_heard_from_as_stored_else_from_its_newest_pass_alone(
    aisle_pass, tmp_path, monkeypatch
) -> None:  # type: ignore[no-untyped-def]
    engine, first_pk, _, _ = aisle_pass
    # the same reads again, less the last one, as the next night's pass of the same shelves
    csv = (tmp_path / "pass.csv").read_text().splitlines(keepends=True)
    (tmp_path / "next.csv").write_text("".join(csv[:-1]))
    second_id = ingest_file(engine, tmp_path / "next.csv", pass_id="P-next").pass_id
    with session_scope(engine) as s:
        second_pk = s.scalar(select(Pass.id).where(Pass.pass_id == second_id))
        rows = s.execute(select(EstimateRow).where(EstimateRow.pass_pk == first_pk)).scalars().all()
        items = [
            ItemEstimate(item_id, np.array([r.x_m, r.y_m, r.z_m]), np.full(3, 0.05), "fair")
            for r, item_id in ((r, s.get(Item, r.item_pk).item_id) for r in rows)
        ]
        next_day = {it.item_id: datetime(2026, 12, 19, tzinfo=UTC) for it in items}
        replace_results(
            s,
            pass_pk=second_pk,
            plugin="hologram",
            plugin_version="1",
            params_hash="h",
            items=items,
            tags=[],
            item_observed_at=next_day,
        )
    _fit_and_decide(engine, first_pk)
    seen: list[set[int]] = []
    real = heard_from.read_centroids  # what the fit and the positions read the reads back with
    monkeypatch.setattr(heard_from, "read_centroids", lambda s, p, i: seen.append(set(p)) or real(s, p, i))

    def answers():  # type: ignore[no-untyped-def]
        with session_scope(engine) as s:
            fit_pass_error_models(s, second_pk)
            refresh_positions(s, pass_pk=second_pk)
            return sorted(
                s.execute(
                    select(ItemPosition.item_pk, ItemPosition.approach_x, ItemPosition.approach_y)
                ).all()
            )

    # estimates stored without where they were heard from: read back from the newest pass alone
    read_here = answers()
    assert seen and all(p == {second_pk} for p in seen)
    assert sum(x is not None for _, x, _ in read_here) > 0
    # stored with them (as a localization stores them): no reads are read back at all
    with session_scope(engine) as s:
        rows = s.scalars(select(EstimateRow).where(EstimateRow.pass_pk == second_pk)).all()
        centres = real(s, {second_pk}, [r.item_pk for r in rows])
        for r in rows:
            r.heard_x_m, r.heard_y_m = (float(v) for v in centres[(second_pk, r.item_pk)][:2])
    seen.clear()
    assert answers() == read_here
    assert seen == []
