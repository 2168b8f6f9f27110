"""A layout and a rig as the arrays the plan computes on."""

from __future__ import annotations

import numpy as np

from shelfscan.planning.expected_crlb import Mount, Radio
from shelfscan.planning.predict import Leg, Scan, Site
from shelfscan.planning.rig import RigSpec
from shelfscan.sites.layout import LayoutSpec


def site_from_layout(layout: LayoutSpec) -> Site:
    """Slots as boxes, tags counted per assigned slot (items without a slot count nowhere)."""
    index = {s.slot_id: i for i, s in enumerate(layout.slots)}
    tags = np.zeros(len(layout.slots))
    for item in layout.items:
        if item.slot_id in index:
            tags[index[item.slot_id]] += len(item.tags)
    return Site(
        slot_id=tuple(s.slot_id for s in layout.slots),
        aisle_id=tuple(s.aisle_id for s in layout.slots),
        min_m=np.array([s.min_m for s in layout.slots], float).reshape(-1, 3),
        max_m=np.array([s.max_m for s in layout.slots], float).reshape(-1, 3),
        tags_per_slot=tags,
        reference_xyz_m=np.array([r.position_m for r in layout.reference_tags], float).reshape(-1, 3),
    )


def scan_from_rig(rig: RigSpec) -> Scan:
    r = rig.reader
    return Scan(
        mounts=tuple(
            Mount(a.port, a.offset_m, a.boresight, a.gain_dbi, a.beamwidth_deg, a.front_to_back_db)
            for a in sorted(rig.antennas, key=lambda a: a.port)
        ),
        radio=Radio(
            read_rate_hz=r.read_rate_hz,
            antenna_dwell_s=r.antenna_dwell_s,
            tx_power_dbm=r.tx_power_dbm,
            cable_loss_db=r.cable_loss_db,
            backscatter_loss_db=r.backscatter_loss_db,
            reader_sensitivity_dbm=r.reader_sensitivity_dbm,
            tag_sensitivity_dbm=rig.tags.sensitivity_dbm,
            noise_rad=r.noise_rad,
            noise_knee_dbm=r.noise_knee_dbm,
        ),
        plan=rig.frequency_plan.plan,
        channel_dwell_s=rig.frequency_plan.channel_dwell_s,
        fixed_frequency_hz=rig.frequency_plan.fixed_frequency_hz,
        speed_m_s=rig.robot.speed_m_s,
        legs=tuple(Leg(tuple(leg.start_m), tuple(leg.end_m), leg.aisle_id) for leg in rig.route),
        pi_ambiguity=r.pi_ambiguity,
    )
