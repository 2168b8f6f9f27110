"""A plugin's orientation candidates are checked where they are stored: bad ones fail the run, naming
the item, and store nothing."""

from __future__ import annotations

import numpy as np
import pytest
import shelfscan.models  # noqa: F401
from shelfscan.db.engine import session_scope
from shelfscan.estimates.models import ItemEstimate as ItemRow
from shelfscan.estimates.service import replace_results
from shelfscan.localize.api import ItemEstimate, Orientation, OrientationCandidate
from shelfscan.passes.models import Pass
from shelfscan.sites.models import Item, Site
from sqlalchemy import func, select

UP = Orientation(np.array([0.0, 0.0, 0.0, 1.0]), 0.0, "+z")
SIDE = Orientation(np.array([0.7071068, 0.0, 0.0, 0.7071068]), 0.0, "-y")


def _pass_and_item(engine) -> int:
    with session_scope(engine) as s:
        site = Site(site_id="S")
        s.add(site)
        s.flush()
        s.add(Item(site_pk=site.id, item_id="BOX-1"))
        p = Pass(pass_id="P", source_sha256="a" * 64, source_name="p.csv", source_format="csv")
        s.add(p)
        s.flush()
        return p.id


@pytest.mark.parametrize(
    "cands,message",
    [
        (((UP, 0.7), (SIDE, 0.6)), r"item 'BOX-1': orientation candidate probabilities .* sum to at most 1"),
        (((UP, -0.1),), r"item 'BOX-1': orientation candidate probabilities"),
        (((UP, 0.2), (SIDE, 0.7)), r"item 'BOX-1': orientation candidates not most probable first"),
    ],
)
def test_bad_candidates_fail_the_run_naming_the_item_and_store_nothing(engine, cands, message):
    pass_pk = _pass_and_item(engine)
    bad = ItemEstimate(
        "BOX-1",
        np.zeros(3),
        np.ones(3),
        "poor",
        None,
        orientation_candidates=tuple(OrientationCandidate(o, p) for o, p in cands),
    )
    with pytest.raises(ValueError, match=message):
        with session_scope(engine) as s:
            replace_results(
                s, pass_pk=pass_pk, plugin="x", plugin_version="1", params_hash="h", tags=[], items=[bad]
            )
    with session_scope(engine) as s:
        assert s.scalar(select(func.count()).select_from(ItemRow)) == 0


def test_good_candidates_are_stored_most_probable_first(engine):
    pass_pk = _pass_and_item(engine)
    est = ItemEstimate(
        "BOX-1",
        np.zeros(3),
        np.ones(3),
        "fair",
        None,
        orientation_candidates=(OrientationCandidate(UP, 0.6), OrientationCandidate(SIDE, 0.4)),
    )
    with session_scope(engine) as s:
        replace_results(
            s, pass_pk=pass_pk, plugin="3dloc", plugin_version="1", params_hash="h", tags=[], items=[est]
        )
    with session_scope(engine) as s:
        row = s.scalars(select(ItemRow)).one()
        assert row.qw is None and row.up_axis is None
        assert [(c["up_axis"], c["probability"]) for c in row.orientation_candidates] == [
            ("+z", 0.6),
            ("-y", 0.4),
        ]
        assert row.orientation_candidates[1]["quaternion_xyzw"] == pytest.approx([0.7071068, 0, 0, 0.7071068])
