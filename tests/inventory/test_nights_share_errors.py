"""Nights over the same shelves repeat their errors: an item seen at the same place night after
night is not settled by the repetition (inventory.fusion P1, inventory.slot_fusion F1)."""

from __future__ import annotations

import sys
from datetime import timedelta
from pathlib import Path

import pytest
from scipy.stats import norm
from shelfscan.config import Settings
from shelfscan.db.engine import create, session_scope
from shelfscan.estimates.models import ItemEstimate
from shelfscan.inventory.models import ItemPosition
from shelfscan.inventory.positions import refresh_positions
from shelfscan.passes.models import Pass
from shelfscan.sites.models import Item
from sqlalchemy import select

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "api"))
from api_seed import T0, seed


def _three_more_nights(db_url: str, item_id: str) -> None:
    """Passes on the three nights after the seed's, each seeing the item where the first did."""
    engine = create(db_url)
    with session_scope(engine) as s:
        item = s.scalar(select(Item).where(Item.item_id == item_id))
        for night in (1, 2, 3):
            at = T0 + timedelta(days=night)
            p = Pass(
                pass_id=f"NIGHT-{night}",
                source_sha256=f"{night:064d}",
                source_name=f"night-{night}.csv",
                source_format="csv",
                started_at=at,
            )
            s.add(p)
            s.flush()
            s.add(
                ItemEstimate(
                    pass_pk=p.id,
                    plugin="mrl",
                    plugin_version="1",
                    params_hash="h",
                    quality="good",
                    observed_at=at,
                    item_pk=item.id,
                    x_m=1.06,
                    y_m=0.5,
                    z_m=0.5,
                    sigma_x_m=0.05,
                    sigma_y_m=0.05,
                    sigma_z_m=0.05,
                )
            )
    engine.dispose()


def _decide(db_url: str, item_id: str, settings: Settings) -> ItemPosition:
    engine = create(db_url)
    with session_scope(engine) as s:
        item = s.scalar(select(Item).where(Item.item_id == item_id))
        refresh_positions(s, item_pks=[item.id], settings=settings)
        row = s.get(ItemPosition, item.id)
        s.expunge(row)
    engine.dispose()
    return row


@pytest.mark.parametrize("rho, status, sigma_m", [(1.0, "uncertain", 0.05), (0.0, "misplaced", 0.025)])
def test_four_nights_that_repeat_one_estimate(db_url: str, rho: float, status: str, sigma_m: float) -> None:
    """EDGE: assigned A, seen 6 cm outside it (sigma 5 cm) on four nights. Taken as one error
    seen four times (rho 1, the default) it still needs a look, with one night's P(A) and sigma;
    taken as four independent errors it would be flagged, its sigma halved."""
    ids = seed(db_url, prefix="NIT")
    _three_more_nights(db_url, ids["EDGE"])
    row = _decide(db_url, ids["EDGE"], Settings(fusion_error_correlation=rho))
    assert row.passes_fused == 4
    assert row.status == status
    ratio = norm.sf(-1.2) / norm.cdf(-1.2)  # L(B) / L(A) of one night
    n_eff = 4 / (1 + 3 * rho)
    assert row.p_assigned == pytest.approx(0.95 / (0.95 + 0.025 * ratio**n_eff), rel=1e-4)
    assert row.sigma_x_m == pytest.approx(sigma_m, rel=1e-6)


def test_the_default_counts_nights_that_agree_as_one() -> None:
    assert Settings().fusion_error_correlation == 1.0
