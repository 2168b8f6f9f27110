"""A small shelf face for the planning tests: bays of 1 m, levels of 0.45 m, 0.5 m deep, at y 0.9-1.4."""

from __future__ import annotations


def layout(n_bays: int = 3, n_levels: int = 4, tags_per_slot: int = 3) -> dict:
    slots, items = [], []
    for b in range(n_bays):
        for level in range(1, n_levels + 1):
            z0 = 0.15 + 0.45 * (level - 1)
            slot_id = f"A01-B{b + 1:02d}-L{level}"
            slots.append(
                {
                    "slot_id": slot_id,
                    "aisle_id": "A01",
                    "min_m": [b, 0.9, z0],
                    "max_m": [b + 1.0, 1.4, z0 + 0.45],
                }
            )
            for _ in range(tags_per_slot):
                n = len(items) + 1
                items.append(
                    {"item_id": f"ITEM-{n:04d}", "slot_id": slot_id, "tags": [{"epc": f"E2{n:022X}"}]}
                )
    return {"site_id": "plan-test", "slots": slots, "items": items}


def rig(n_bays: int = 3, **changes: object) -> dict:
    doc = {
        "rig_id": "test",
        "antennas": [
            {"port": 1, "offset_m": [0.0, 0.25, 0.75], "boresight": [0.0, 1.0, 0.0]},
            {"port": 2, "offset_m": [0.0, 0.25, 1.55], "boresight": [0.0, 1.0, 0.0]},
        ],
        "reader": {"read_rate_hz": 400.0},
        "frequency_plan": {"plan": "fixed"},
        "robot": {"speed_m_s": 0.3},
        "route": [{"start_m": [-1.5, 0.0], "end_m": [n_bays + 1.5, 0.0], "aisle_id": "A01"}],
    }
    doc.update(changes)
    return doc
