"""From a pass's read table and the site layout to a plugin's :class:`PassData`.

The one path every caller takes (the runner, benchmarks, tests), so a plugin sees the same input
whether a pass came from the database, the simulator or a CSV.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from shelfscan.localize.api import (
    ItemLayout,
    PassCalibration,
    PassData,
    ReadGroup,
    ReferenceTag,
    SlotBox,
    Surface,
    Sweep,
    TagLayout,
)
from shelfscan.localize.sweeps import find_sweeps
from shelfscan.localize.track_correction import corrected_pass
from shelfscan.passes.table import ReadTable, size


def _reader_keys(reader_id: np.ndarray) -> np.ndarray:
    return np.array(["" if r is None else str(r) for r in reader_id], dtype=object)


def group_reads(reads: ReadTable) -> tuple[ReadGroup, ...]:
    """Split the table into per (EPC, reader, antenna) groups, each sorted by time."""
    n = size(reads)
    if n == 0:
        return ()
    readers = _reader_keys(reads["reader_id"])
    order = np.lexsort((reads["t_s"], reads["antenna_port"], readers, reads["epc"]))
    epc, rdr, port = reads["epc"][order], readers[order], reads["antenna_port"][order]
    change = np.ones(n, dtype=bool)
    change[1:] = (epc[1:] != epc[:-1]) | (rdr[1:] != rdr[:-1]) | (port[1:] != port[:-1])
    starts = np.flatnonzero(change)
    ends = np.append(starts[1:], n)
    xyz = np.column_stack([reads["antenna_x_m"], reads["antenna_y_m"], reads["antenna_z_m"]])[order]
    bore = np.column_stack([reads["boresight_x"], reads["boresight_y"], reads["boresight_z"]])[order]
    cols = {
        name: reads[name][order]
        for name in ("t_s", "phase_rad", "rssi_dbm", "frequency_hz", "channel_index", "doppler_hz")
    }
    groups = []
    for a, b in zip(starts, ends, strict=True):
        groups.append(
            ReadGroup(
                epc=str(epc[a]),
                antenna_port=int(port[a]),
                reader_id=rdr[a] or None,
                t_s=cols["t_s"][a:b],
                antenna_xyz_m=xyz[a:b],
                boresight_xyz=bore[a:b],
                phase_rad=cols["phase_rad"][a:b],
                rssi_dbm=cols["rssi_dbm"][a:b],
                frequency_hz=cols["frequency_hz"][a:b],
                channel_index=cols["channel_index"][a:b],
                doppler_hz=cols["doppler_hz"][a:b],
            )
        )
    return tuple(groups)


def antenna_sweeps(reads: ReadTable, **options: float) -> tuple[Sweep, ...]:
    """The straight sweeps of every (reader, antenna) in the pass, numbered in time order."""
    if size(reads) == 0:
        return ()
    readers = _reader_keys(reads["reader_id"])
    xyz = np.column_stack([reads["antenna_x_m"], reads["antenna_y_m"], reads["antenna_z_m"]])
    bore = np.column_stack([reads["boresight_x"], reads["boresight_y"], reads["boresight_z"]])
    found: list[Sweep] = []
    for reader in sorted(set(readers)):
        for port in np.unique(reads["antenna_port"][readers == reader]):
            mask = (readers == reader) & (reads["antenna_port"] == port)
            found.extend(
                find_sweeps(
                    reads["t_s"][mask],
                    xyz[mask],
                    bore[mask],
                    antenna_port=int(port),
                    reader_id=reader or None,
                    **options,
                )
            )
    found.sort(key=lambda s: (s.t_start_s, s.reader_id or "", s.antenna_port))
    return tuple(Sweep(**{**s.__dict__, "sweep_id": i}) for i, s in enumerate(found))


def _vector(value: Any, default: Iterable[float] | None) -> np.ndarray | None:
    if value is None:
        return None if default is None else np.asarray(list(default), dtype=float)
    return np.asarray(value, dtype=float)


def layout_items(
    layout: Mapping[str, Any], epcs: Iterable[str]
) -> tuple[dict[str, ItemLayout], dict[str, str]]:
    """The layout (formats.md section 3 form) of the items that own any of ``epcs``."""
    wanted = {e.upper() for e in epcs}
    items: dict[str, ItemLayout] = {}
    tag_items: dict[str, str] = {}
    for item in layout.get("items", []):
        tags = item.get("tags", [])
        if not any(str(t["epc"]).upper() in wanted for t in tags):
            continue
        item_id = item["item_id"]
        items[item_id] = ItemLayout(
            item_id=item_id,
            sku=item.get("sku"),
            slot_id=item.get("slot_id"),
            dims_m=_vector(item.get("dims_m"), None),
            tags=tuple(
                TagLayout(
                    epc=str(t["epc"]).upper(),
                    item_id=item_id,
                    offset_m=_vector(t.get("offset_m"), (0.0, 0.0, 0.0)),  # type: ignore[arg-type]
                    axis=_vector(t.get("axis"), None),
                    array=t.get("array"),
                    index=t.get("index"),
                )
                for t in tags
            ),
        )
        for t in tags:
            tag_items[str(t["epc"]).upper()] = item_id
    return items, tag_items


def layout_slots(layout: Mapping[str, Any]) -> tuple[SlotBox, ...]:
    """The layout's slots (formats.md section 3) as boxes, sorted by slot id."""
    return tuple(
        SlotBox(
            slot_id=str(s["slot_id"]),
            aisle_id=s.get("aisle_id"),
            min_m=np.asarray(s["min_m"], dtype=float),
            max_m=np.asarray(s["max_m"], dtype=float),
        )
        for s in sorted(layout.get("slots", []), key=lambda s: str(s["slot_id"]))
    )


def layout_surfaces(layout: Mapping[str, Any]) -> tuple[Surface, ...]:
    """The layout's reflecting ``surfaces`` (optional; absent in older files), normals made unit."""
    out = []
    for s in layout.get("surfaces", []) or []:
        normal = np.asarray(s["normal"], dtype=float)
        out.append(
            Surface(
                surface_id=str(s["surface_id"]),
                kind=s["kind"],
                point_m=np.asarray(s["point_m"], dtype=float),
                normal_xyz=normal / np.linalg.norm(normal),
                min_m=np.asarray(s["min_m"], dtype=float)
                if s.get("min_m") is not None
                else np.full(3, np.nan),
                max_m=np.asarray(s["max_m"], dtype=float)
                if s.get("max_m") is not None
                else np.full(3, np.nan),
                reflection=float(s["reflection"]) if s.get("reflection") is not None else float("nan"),
            )
        )
    return tuple(sorted(out, key=lambda s: s.surface_id))


def _slots_near(slots: tuple[SlotBox, ...], items: Mapping[str, ItemLayout]) -> tuple[SlotBox, ...]:
    own = {i.slot_id for i in items.values() if i.slot_id is not None}
    aisles = {s.aisle_id for s in slots if s.slot_id in own and s.aisle_id is not None}
    return tuple(s for s in slots if s.slot_id in own or (s.aisle_id is not None and s.aisle_id in aisles))


def layout_pass_data(
    pass_id: str,
    layout: Mapping[str, Any] | None,
    epcs: Iterable[str],
    *,
    sweeps: tuple[Sweep, ...] = (),
    robot_id: str | None = None,
    calibration: PassCalibration | None = None,
) -> PassData:
    """The pass's data without its reads (no ``groups``): the layout of the items that own any of
    ``epcs`` and the site geometry near them, as :func:`build_pass_data` gives them when ``epcs``
    are the EPCs it has reads of."""
    layout = layout or {}
    references = tuple(
        ReferenceTag(epc=str(r["epc"]).upper(), position_m=np.asarray(r["position_m"], dtype=float))
        for r in layout.get("reference_tags", [])
    )
    items, tag_items = layout_items(layout, epcs)
    return PassData(
        pass_id=pass_id,
        groups=(),
        sweeps=sweeps,
        items=items,
        tag_items=tag_items,
        reference_tags=references,
        slots=_slots_near(layout_slots(layout), items),
        surfaces=layout_surfaces(layout),
        calibration=calibration,
        robot_id=robot_id,
    )


def build_pass_data(
    pass_id: str,
    reads: ReadTable,
    layout: Mapping[str, Any] | None = None,
    *,
    sweeps: tuple[Sweep, ...] | None = None,
    epcs: Iterable[str] | None = None,
    robot_id: str | None = None,
    calibration: PassCalibration | None = None,
) -> PassData:
    """Everything a localizer needs about one pass.

    With a ``calibration`` that corrected the track, every antenna position and sweep is moved
    by it (``track_correction.corrected_pass``). ``epcs`` restricts the groups to those tags
    (reference tags are always kept, since plugins may calibrate with them); the sweeps are always found from the whole pass's trajectory. Site
    geometry: ``slots`` are the layout's slots in the aisles of the pass's items (and the items'
    own slots), so that a pass of one aisle of a large site gets a few hundred; ``surfaces`` all of
    the layout's reflecting planes.
    """
    layout = layout or {}
    if sweeps is None:
        sweeps = antenna_sweeps(reads)
    groups = group_reads(reads)
    if epcs is not None:
        references = {str(r["epc"]).upper() for r in layout.get("reference_tags", [])}
        keep = {e.upper() for e in epcs} | references
        groups = tuple(g for g in groups if g.epc in keep)
    data = layout_pass_data(
        pass_id, layout, {g.epc for g in groups}, sweeps=sweeps, robot_id=robot_id, calibration=calibration
    )
    # the calibration's track correction moves the antennas every localizer sees
    return corrected_pass(replace(data, groups=groups))
