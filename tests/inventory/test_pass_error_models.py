"""A pass's error model through the database: fitted on the stored estimates, kept on them, and
used by the positions and slot decisions refreshed from them (on the configured backend)."""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
import pytest
import shelfscan.models  # noqa: F401
from shelfscan.db.engine import create, session_scope
from shelfscan.estimates.models import ItemEstimate as ItemRow
from shelfscan.estimates.models import PassErrorModel
from shelfscan.estimates.models import TagEstimate as TagRow
from shelfscan.estimates.service import replace_results
from shelfscan.inventory import error_model
from shelfscan.inventory.models import ItemPosition
from shelfscan.inventory.pass_error_models import fit_pass_error_models, load_models
from shelfscan.inventory.positions import refresh_positions
from shelfscan.inventory.queries import tag_positions
from shelfscan.localize.api import ItemEstimate, TagEstimate
from shelfscan.passes.models import Pass
from shelfscan.sites.models import Item, Site, Slot, Tag
from sqlalchemy import func, select

BAYS, LEVELS = 10, 4
SIZE_M = np.array([1.0, 0.5, 0.45])
N_ITEMS = 120
CLAIMED_SIGMA_M = np.array([0.03, 0.05, 0.04])


@pytest.fixture
def stored(db_url):  # type: ignore[no-untyped-def]
    """A rack of 40 slots, 120 items in their slots, one pass whose ``hologram`` estimates are off
    by 3x their claimed sigma, and a 30 % share lost by about half a metre per axis; of the last two
    items, one is seen one bay (1 m) from its slot, the other six bays, both with a small sigma. A
    second plugin gives its own slot probabilities. Every item was heard best from
    ``0.5 + 0.55 z`` (its true height), give or take 3 cm."""
    rng = np.random.default_rng(7)
    engine = create(db_url)
    with session_scope(engine) as s:
        site = Site(site_id="EM-site")
        s.add(site)
        s.flush()
        slots = []
        for b in range(BAYS):
            for lv in range(LEVELS):
                lo = np.array([b, 0.0, lv]) * SIZE_M
                hi = lo + SIZE_M
                slots.append(
                    Slot(
                        site_pk=site.id,
                        slot_id=f"EM-{b}-{lv}",
                        min_x_m=lo[0],
                        min_y_m=lo[1],
                        min_z_m=lo[2],
                        max_x_m=hi[0],
                        max_y_m=hi[1],
                        max_z_m=hi[2],
                    )
                )
        s.add_all(slots)
        s.flush()
        which = rng.integers(0, len(slots), N_ITEMS)
        which[-2:] = 2 * LEVELS + 1  # bay 2, level 1: seven bays of rack on its right
        items = [
            Item(site_pk=site.id, item_id=f"EM-{i:03d}", slot_pk=slots[k].id) for i, k in enumerate(which)
        ]
        s.add_all(items)
        s.flush()
        s.add_all([Tag(epc=f"EE{i:04d}", item_pk=item.id) for i, item in enumerate(items)])
        p = Pass(
            pass_id="EM-P1",
            source_sha256="e" * 64,
            source_name="em.csv",
            source_format="csv",
            started_at=datetime(2026, 12, 13, 2, 0, tzinfo=UTC),
        )
        s.add(p)
        s.flush()
        estimates = []
        heard = {}
        for i, k in enumerate(which):
            lo = np.array([slots[k].min_x_m, slots[k].min_y_m, slots[k].min_z_m])
            x = lo + rng.uniform(size=3) * SIZE_M
            heard[items[i].item_id] = 0.5 + 0.55 * x[2] + 0.03 * rng.normal()
            mu = x + rng.normal(size=3) * 3.0 * CLAIMED_SIGMA_M
            if rng.uniform() < 0.3:
                mu = mu + rng.normal(size=3) * 0.5
            if i >= N_ITEMS - 2:
                mu = lo + SIZE_M / 2 + np.array([1.0 if i == N_ITEMS - 1 else 6.0, 0.0, 0.0])
            estimates.append(ItemEstimate(items[i].item_id, mu, CLAIMED_SIGMA_M.copy(), "fair"))
        common = dict(pass_pk=p.id, plugin_version="1", params_hash="h")
        # each item's one tag, seen where the item was
        tags = [TagEstimate(f"EE{i:04d}", e.position_m, e.sigma_m, "fair") for i, e in enumerate(estimates)]
        replace_results(s, plugin="hologram", items=estimates, tags=tags, item_heard_height_m=heard, **common)
        own = [
            ItemEstimate(
                items[0].item_id,
                estimates[0].position_m,
                CLAIMED_SIGMA_M,
                "fair",
                slot_probabilities={slots[0].slot_id: 0.9},
            )
        ]
        replace_results(s, plugin="shelfml", items=own, tags=[], **common)
        models = fit_pass_error_models(s, p.id)
        refresh_positions(s, pass_pk=p.id)
        pass_pk = p.id
    yield engine, pass_pk, models, (items[-1].id, items[-2].id)
    engine.dispose()


def test_the_model_is_fitted_per_plugin_and_kept_on_its_estimates(stored) -> None:  # type: ignore[no-untyped-def]
    engine, pass_pk, models, _ = stored
    assert set(models["item"]) == {"hologram"}  # shelfml gave its own probabilities: its word stands
    m = models["item"]["hologram"]
    assert m.n_items == N_ITEMS
    assert 2.0 <= m.sigma_scale <= 4.8
    assert 0.1 <= m.p_outlier <= 0.5
    with session_scope(engine) as s:
        assert load_models(s, [pass_pk]) == {(pass_pk, "hologram"): m}
        assert (
            s.scalar(select(func.count()).select_from(ItemRow).where(ItemRow.pass_pk == pass_pk))
            == N_ITEMS + 1
        )
        # a re-run replaces the pass's models (one for items, one for tags), never adds to them
        fit_pass_error_models(s, pass_pk)
        assert s.scalar(select(func.count()).select_from(PassErrorModel)) == 2


def test_the_heard_heights_map_is_fitted_for_items_and_kept(stored) -> None:  # type: ignore[no-untyped-def]
    engine, pass_pk, models, _ = stored
    height = models["item"]["hologram"].height
    assert height is not None
    assert abs(height.slope - 0.55) < 0.05 and abs(height.offset_m - 0.5) < 0.05
    # 3 cm of noise plus the spread of heights within a 0.45 m level about its middle (V1's fit)
    assert 0.04 <= height.scale_m < 0.12
    assert models["tag"]["hologram"].height is None  # tags carry no heard height
    with session_scope(engine) as s:
        stored_heard = s.scalars(select(ItemRow.heard_height_m).where(ItemRow.plugin == "hologram")).all()
        assert len(stored_heard) == N_ITEMS and all(h is not None for h in stored_heard)
        assert load_models(s, [pass_pk])[(pass_pk, "hologram")].height == height


def test_tags_report_the_spread_of_their_own_model_beside_the_plugins_sigma(stored) -> None:  # type: ignore[no-untyped-def]
    engine, _, models, _ = stored
    tag_model = models["tag"]["hologram"]
    assert tag_model.n_items == N_ITEMS
    with session_scope(engine) as s:
        rows = tag_positions(s, pass_id="EM-P1")
    assert len(rows) == N_ITEMS
    for row in rows[:3]:
        assert row["plugin_sigma_m"] == CLAIMED_SIGMA_M.tolist()
        np.testing.assert_allclose(row["sigma_m"], tag_model.total_sigma_m(CLAIMED_SIGMA_M))
        assert all(a > 2 * b for a, b in zip(row["sigma_m"], row["plugin_sigma_m"], strict=True))


def test_positions_report_the_sigma_that_held_and_only_estimates_beyond_the_lost_spread_are_flagged(
    stored,
) -> None:  # type: ignore[no-untyped-def]
    engine, _, models, (next_bay_pk, six_bays_pk) = stored
    m = models["item"]["hologram"]
    with session_scope(engine) as s:
        near = s.scalar(select(ItemPosition).where(ItemPosition.item_pk == next_bay_pk))
        far = s.scalar(select(ItemPosition).where(ItemPosition.item_pk == six_bays_pk))
        # the mixture's spread, the lost estimates' share included, not the plugin's 3-5 cm
        expected = m.total_sigma_m(CLAIMED_SIGMA_M)
        np.testing.assert_allclose([near.sigma_x_m, near.sigma_y_m, near.sigma_z_m], expected, rtol=1e-9)
        assert np.all(expected > 2 * CLAIMED_SIGMA_M)
        # one bay off at a claimed 3 cm: the plugin alone flags it with confidence 1.0, but on this
        # pass a lost estimate lands that far often
        assert near.status == "uncertain"
        assert 0.05 <= near.p_assigned <= 0.95
        # six bays off is beyond what lost estimates of this pass do
        assert far.status == "misplaced"


def test_the_order_in_which_estimates_were_stored_does_not_change_the_model(stored, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    # shards store their rows in the order they finish; the fits subsample evenly over the rows
    engine, pass_pk, _, _ = stored
    monkeypatch.setattr(error_model, "MAX_FIT_ITEMS", 40)
    with session_scope(engine) as s:
        first = fit_pass_error_models(s, pass_pk)
        rows = s.execute(
            select(ItemRow, Item.item_id)
            .join(Item, Item.id == ItemRow.item_pk)
            .where(ItemRow.pass_pk == pass_pk, ItemRow.plugin == "hologram")
        ).all()
        items = [
            ItemEstimate(
                item_id,
                np.array([r.x_m, r.y_m, r.z_m]),
                np.array([r.sigma_x_m, r.sigma_y_m, r.sigma_z_m]),
                "fair",
            )
            for r, item_id in rows
        ]
        heard = {item_id: r.heard_height_m for r, item_id in rows}
        tags = [
            TagEstimate(
                t.epc,
                np.array([t.x_m, t.y_m, t.z_m]),
                np.array([t.sigma_x_m, t.sigma_y_m, t.sigma_z_m]),
                "fair",
            )
            for t in s.scalars(select(TagRow).where(TagRow.pass_pk == pass_pk, TagRow.plugin == "hologram"))
        ]
        replace_results(
            s,
            pass_pk=pass_pk,
            plugin="hologram",
            plugin_version="1",
            params_hash="h",
            items=items[::-1],
            tags=tags[::-1],
            item_heard_height_m=heard,
        )
        again = fit_pass_error_models(s, pass_pk)
    assert again["item"]["hologram"].n_items == N_ITEMS
    assert again == first
