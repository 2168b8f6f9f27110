"""plan_site and suggest: decidability from predicted sigma, and the search for a fix."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _site import layout, rig
from shelfscan.planning.efficiency import efficiency_for
from shelfscan.planning.rig import parse_rig
from shelfscan.planning.service import plan_site, suggest, with_added_antenna
from shelfscan.sites.layout import parse_layout

NARROW = {"boresight": [0.0, 1.0, 0.0], "beamwidth_deg": 20.0, "front_to_back_db": 40.0}


def test_a_rig_blind_to_the_upper_levels_predicts_them_undecidable_and_speed_does_not_help() -> None:
    site = parse_layout(layout(n_bays=3, n_levels=4))
    blind = parse_rig(
        rig(
            antennas=[
                {"port": 1, "offset_m": [0.0, 0.25, 0.3], **NARROW},
                {"port": 2, "offset_m": [0.0, 0.25, 0.6], **NARROW},
            ]
        )
    )
    plan = plan_site(site, blind, efficiency=1.0)
    top = [s for s in plan.slots if s.slot_id.endswith("L4")]
    assert top and all(not s.decidable and s.read_share == 0 and not np.isfinite(s.sigma_m[2]) for s in top)
    assert {s.slot_id for s in top} <= set(plan.undecidable)
    by_kind = {s.kind: s for s in suggest(site, blind, plan)}
    assert by_kind["speed"].value is None  # no speed reads a tag the beam never powers
    assert len(by_kind["speed"].tried) == 6


def test_an_added_antenna_at_the_suggested_height_makes_every_slot_decidable() -> None:
    site = parse_layout(layout(n_bays=3, n_levels=4))
    low = {"boresight": [0.0, 1.0, 0.0], "beamwidth_deg": 50.0, "front_to_back_db": 30.0}
    two_low = parse_rig(
        rig(
            antennas=[
                {"port": 1, "offset_m": [0.0, 0.25, 0.45], **low},
                {"port": 2, "offset_m": [0.0, 0.25, 0.9], **low},
            ]
        )
    )
    plan = plan_site(site, two_low, efficiency=1.0)
    assert plan.undecidable and all(s.endswith(("L3", "L4")) for s in plan.undecidable)
    by_kind = {s.kind: s for s in suggest(site, two_low, plan)}
    height = by_kind["antenna_height"].value
    assert height is not None and height > 0.9
    assert not plan_site(site, with_added_antenna(two_low, height), efficiency=1.0).undecidable


def test_a_large_efficiency_factor_makes_slots_undecidable() -> None:
    site = parse_layout(layout(n_bays=3, n_levels=2))
    good = plan_site(site, parse_rig(rig()), efficiency=1.0)
    assert not good.undecidable and all(np.all(np.isfinite(s.sigma_m)) for s in good.slots)
    poor = plan_site(site, parse_rig(rig()), efficiency=1000.0)
    assert len(poor.undecidable) == len(poor.slots)
    np.testing.assert_allclose(
        [s.sigma_m for s in poor.slots], 1000.0 * np.array([s.bound_m for s in poor.slots])
    )


def test_the_stored_factor_names_where_it_was_measured() -> None:
    for plan in ("fixed", "fcc"):
        eff = efficiency_for(plan)
        assert eff.factor > 0
        presets = set(eff.source["presets"])
        assert presets and not presets & {"aisle", "warehouse"}
        assert eff.source["command"].startswith(
            ".venv/bin/python tests/benchmarks/bench_planning_efficiency.py"
        )
