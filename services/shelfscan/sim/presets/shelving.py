"""A warehouse aisle and a whole warehouse of them.

Geometry (map ``x`` along the aisles, ``z`` up): aisle ``k`` is centred on ``y = k * AISLE_PITCH_M``;
its racks' faces stand 0.9 m either side of the centre line (a 1.8 m aisle), 0.5 m deep,
with a metal back panel.
Bays are 1 m wide between racking uprights, levels 0.45 m high from 0.15 m. Slot ids are
``A<aisle>-B<bay>-L<level>``; the ``+y`` face has bays 1..n, the ``-y`` face n+1..2n.

``aisle`` fills the ``+y`` face of one aisle (the ``-y`` rack is a reflector only); ``warehouse``
fills both faces of many aisles and drives every aisle out and back (serpentine), so the two stacked
antennas on the robot's left see each face once. Slots hold either single-tag items side by side
or two 3DLoc tag-array boxes; a few single-tag items stand in a slot other than their assigned one
(``misplaced``); reference tags sit on the front uprights at surveyed positions.
"""

from __future__ import annotations

import math

import numpy as np

from shelfscan.errors import InputError
from shelfscan.sim.config import SimConfig
from shelfscan.sim.motion import Route
from shelfscan.sim.presets.tag_array import array_tags, layout_tag
from shelfscan.sim.rig import AntennaMount, RobotRig
from shelfscan.sim.rotation import orientation_record, yaw_matrix, yaw_orientation_record
from shelfscan.sim.scene import TAG_LENGTH_M, Face, Scene, TagSet, build_scene, epc_for, surface_record
from shelfscan.sim.tag_scattering import neighbour_scatterers

AISLE_PITCH_M = 3.2
FACE_Y_M = 0.9
BACK_Y_M = 1.4
BAY_M = 1.0
LEVEL_Z0_M = 0.15
LEVEL_M = 0.45
UPRIGHT_TOP_M = 2.4
BOX_DIMS_M = np.array([0.45, 0.40, 0.30])
FILL_PROB = 0.9
#: chance that a single item carries a second one on top (assumed), if the level has room for it
STACK_PROB = 0.15
#: free height kept under the next level's deck (assumed: room to slide an item in)
LEVEL_CLEARANCE_M = 0.03
#: the lowest single item (the low end of the item heights drawn)
MIN_ITEM_HEIGHT_M = 0.1
#: gap kept between neighbouring items' footprints in a slot
GAP_M = 0.005
#: with ``tag_rcs_m2`` > 0: the nearest tags on the same face that scatter a tag's signal, and how far
NEIGHBOUR_TAGS = 4
NEIGHBOUR_RANGE_M = 1.0
_CODE = {"aisle": 0x5A01, "warehouse": 0x5A02}


def defaults(preset: str, config: SimConfig) -> SimConfig:
    config.frequency_plan = "fcc"
    config.pi_ambiguity = True
    config.speed_m_s = 0.3
    config.n_levels = 4
    config.items_per_slot = 3
    config.box_fraction = 0.15
    config.n_misplaced = 3
    if preset == "aisle":
        config.n_aisles = 1
        config.n_bays = 10
    else:
        config.n_aisles = 123
        config.n_bays = 40
        config.speed_m_s = 0.4
        config.n_misplaced = 100
    return config


def _mm10(values: tuple[float, float, float]) -> tuple[float, float, float]:
    return tuple(round(float(v), 4) for v in values)  # type: ignore[return-value]


def footprint_half_m(dims_m: tuple[float, float, float], yaw_rad: float) -> tuple[float, float]:
    """Half extents in map ``x`` and ``y`` of an item of ``dims_m`` turned by ``yaw_rad`` about z."""
    c, s = abs(math.cos(yaw_rad)), abs(math.sin(yaw_rad))
    return 0.5 * (c * dims_m[0] + s * dims_m[1]), 0.5 * (s * dims_m[0] + c * dims_m[1])


def front_face_tag_offset_m(
    dims_m: tuple[float, float, float], angle_rad: float, u_x: float, u_z: float
) -> tuple[float, float, float]:
    """A tag's centre on the item's front (``-y``) face, anywhere the whole inlay fits on it.

    The inlay (``TAG_LENGTH_M`` long, at ``angle_rad`` from the item's ``x`` in the face) keeps
    half its projected length from each edge; ``u_x``, ``u_z`` in ``[0, 1)`` place it uniformly in
    what is left (an item narrower than its inlay gets it centred on that axis).
    """
    half_x = max(0.0, 0.5 * dims_m[0] - 0.5 * TAG_LENGTH_M * abs(math.cos(angle_rad)))
    half_z = max(0.0, 0.5 * dims_m[2] - 0.5 * TAG_LENGTH_M * abs(math.sin(angle_rad)))
    return ((2.0 * u_x - 1.0) * half_x, -0.5 * dims_m[1], (2.0 * u_z - 1.0) * half_z)


def surveyed_surfaces(
    config: SimConfig,
    n_aisles: int,
    n_bays: int,
    sides: tuple[int, ...],
    floor: tuple[np.ndarray, np.ndarray, float],
) -> list[dict]:
    """layout.json ``surfaces``: the planes a site survey gives, the nominal ones the simulation uses.

    The floor; per aisle and filled rack face the metal back panel (``A01-back-L`` for the ``+y``
    face, the robot's left driving ``+x``; ``-R`` for ``-y``), and the front plane of the rack
    across the aisle whose goods reflect (``A01-front-R``: the faces of the ``-y`` rack, seen by the
    ``+y`` face's tags), each over the rack's extent, with its normal toward the aisle.
    """
    x_max = n_bays * BAY_M
    out = [surface_record("floor", "floor", *floor)]
    for aisle in range(n_aisles):
        y_c = aisle * AISLE_PITCH_M
        for side in sides:
            name = "L" if side > 0 else "R"
            y_back = y_c + side * BACK_Y_M
            out.append(
                surface_record(
                    f"A{aisle + 1:02d}-back-{name}",
                    "shelf_back",
                    (0.0, y_back, 0.0),
                    (0.0, -side, 0.0),
                    config.metal_gamma,
                    (0.0, y_back, 0.0),
                    (x_max, y_back, UPRIGHT_TOP_M),
                )
            )
        for side in sides:
            # the goods across the aisle from this face reflect its tags' reads
            name = "R" if side > 0 else "L"
            y_front = y_c - side * FACE_Y_M
            out.append(
                surface_record(
                    f"A{aisle + 1:02d}-front-{name}",
                    "other",
                    (0.0, y_front, 0.0),
                    (0.0, side, 0.0),
                    config.wall_gamma,
                    (0.0, y_front, 0.0),
                    (x_max, y_front, UPRIGHT_TOP_M),
                )
            )
    return out


def _slot_id(aisle: int, bay: int, level: int) -> str:
    return f"A{aisle + 1:02d}-B{bay:02d}-L{level}"


def build(preset: str, config: SimConfig, rng: np.random.Generator, seed: int) -> Scene:
    n_aisles, n_bays, n_levels = int(config.n_aisles), int(config.n_bays), int(config.n_levels)
    per_slot = int(config.items_per_slot)
    sides = (1,) if preset == "aisle" else (1, -1)
    code = _CODE[preset]
    tags = TagSet()
    per_tag_planes: list[np.ndarray] = []
    lines_xy: list[np.ndarray] = []
    faces: list[Face] = []
    slots, items, reference_tags = [], [], []
    truth_items: dict[str, dict] = {}
    # sub-slot places left empty, where misplaced items may end up: (slot_id, centre x, y, z deck, face)
    empty_places: list[tuple[str, float, float, float, int, int, int]] = []
    single_items: list[int] = []  # indices into `items` of single-tag items
    n_tag = n_ref = n_single = n_box = 0

    def tag_physics(aisle: int, side: int, bay_x0: float) -> None:
        y_c = aisle * AISLE_PITCH_M
        per_tag_planes.append(
            (
                (0.0, y_c + side * BACK_Y_M, 0.0, 0.0, -side, 0.0, config.metal_gamma),
                (0.0, y_c - side * FACE_Y_M, 0.0, 0.0, side, 0.0, config.wall_gamma),
            )
        )
        lines_xy.append(((bay_x0, y_c + side * FACE_Y_M), (bay_x0 + BAY_M, y_c + side * FACE_Y_M)))

    def place_single(
        dims: tuple[float, float, float],
        yaw: float,
        centre: tuple[float, float, float],
        tag_angle_rad: float,
        u_x: float,
        u_z: float,
        slot_id: str,
        face_id: int,
        aisle: int,
        side: int,
        bay_x0: float,
        stacked_on: str | None = None,
    ) -> str:
        """One single-tag item: its tag anywhere on its front (item ``-y``) face; returns its id."""
        nonlocal n_single, n_tag
        n_single += 1
        c, s_ = math.cos(yaw), math.sin(yaw)
        offset = front_face_tag_offset_m(dims, tag_angle_rad, u_x, u_z)
        axis = (math.cos(tag_angle_rad), 0.0, math.sin(tag_angle_rad))
        # item -> map: rotation about z by yaw, then the centroid
        xyz = (
            centre[0] + c * offset[0] - s_ * offset[1],
            centre[1] + s_ * offset[0] + c * offset[1],
            centre[2] + offset[2],
        )
        n_tag += 1
        epc = epc_for(code, n_tag)
        tags.add(epc, xyz, (c * axis[0], s_ * axis[0], axis[2]), (s_, -c, 0.0), face_id)
        tag_physics(aisle, side, bay_x0)
        item_id = f"ITEM-{n_single:06d}"
        items.append(
            {
                "item_id": item_id,
                "sku": f"SKU-{int(rng.integers(1, 500)):03d}",
                "slot_id": slot_id,
                "dims_m": [round(float(v), 4) for v in dims],
                "tags": [
                    {
                        "epc": epc,
                        "offset_m": [round(float(v), 6) for v in offset],
                        "axis": [round(v, 6) for v in axis],
                    }
                ],
            }
        )
        truth_items[item_id] = {
            "position_m": [round(float(v), 6) for v in centre],
            "slot_id": slot_id,
            "orientation": yaw_orientation_record(yaw),
            "_tag": len(tags.epc) - 1,
            "_dims_z": dims[2],
        }
        if stacked_on is not None:
            truth_items[item_id]["stacked_on"] = stacked_on
        return item_id

    for aisle in range(n_aisles):
        y_c = aisle * AISLE_PITCH_M
        for side in sides:
            face_id = len(faces)
            faces.append(
                Face(np.array([-np.inf, y_c - FACE_Y_M, -np.inf]), np.array([np.inf, y_c + FACE_Y_M, np.inf]))
            )
            y_face, y_back = y_c + side * FACE_Y_M, y_c + side * BACK_Y_M
            y_lo, y_hi = min(y_face, y_back), max(y_face, y_back)
            base_yaw = 0.0 if side > 0 else np.pi
            for b in range(n_bays):
                bay = b + 1 if side > 0 else n_bays + b + 1
                x0 = float(b) * BAY_M
                for level in range(1, n_levels + 1):
                    z0 = LEVEL_Z0_M + (level - 1) * LEVEL_M
                    slot_id = _slot_id(aisle, bay, level)
                    slots.append(
                        {
                            "slot_id": slot_id,
                            "aisle_id": f"A{aisle + 1:02d}",
                            "min_m": [x0, round(y_lo, 6), round(z0, 6)],
                            "max_m": [x0 + BAY_M, round(y_hi, 6), round(z0 + LEVEL_M, 6)],
                        }
                    )
                    y_mid = 0.5 * (y_face + y_back)
                    if rng.random() < config.box_fraction:
                        for j in range(2):
                            if rng.random() > FILL_PROB:
                                continue
                            n_box += 1
                            yaw = base_yaw + np.pi * rng.integers(2) + np.radians(rng.uniform(-3, 3))
                            r = yaw_matrix(np.array(yaw))
                            centre = np.array(
                                [
                                    x0 + 0.25 + 0.5 * j + rng.uniform(-0.02, 0.02),
                                    y_mid + rng.uniform(-0.03, 0.03),
                                    z0 + 0.5 * BOX_DIMS_M[2],
                                ]
                            )
                            item_id = f"BOX-{n_box:06d}"
                            layout_tags = []
                            for tag in array_tags(BOX_DIMS_M, config.array_spacing_m, config.tags_per_array):
                                n_tag += 1
                                epc = epc_for(code, n_tag)
                                tags.add(
                                    epc, centre + r @ tag.offset_m, r @ tag.axis, r @ tag.face_normal, face_id
                                )
                                tag_physics(aisle, side, x0)
                                layout_tags.append(layout_tag(epc, tag))
                            items.append(
                                {
                                    "item_id": item_id,
                                    "sku": "SKU-BOX",
                                    "slot_id": slot_id,
                                    "dims_m": [float(v) for v in BOX_DIMS_M],
                                    "tags": layout_tags,
                                }
                            )
                            truth_items[item_id] = {
                                "position_m": [round(float(v), 6) for v in centre],
                                "slot_id": slot_id,
                                "orientation": orientation_record(r),
                            }
                        continue
                    width = BAY_M / per_slot
                    for j in range(per_slot):
                        cx = x0 + (j + 0.5) * width
                        if rng.random() > FILL_PROB:
                            empty_places.append((slot_id, cx, y_mid, z0, face_id, aisle, side))
                            continue
                        u = rng.random(8)
                        # to the 0.1 mm the layout records, so layout, truth and reads agree exactly
                        dims = _mm10(
                            (
                                0.12 + u[0] * (min(0.30, 0.95 * width) - 0.12),
                                0.2 + 0.2 * u[1],
                                0.1 + 0.25 * u[2],
                            )
                        )
                        turn = 0 if u[3] < 0.7 else int(rng.integers(1, 4))
                        if turn % 2 and dims[1] > width - 2.0 * GAP_M:
                            turn += 1  # sideways only where it fits its place: else back to front
                        yaw = base_yaw + 0.5 * math.pi * turn + math.radians(rng.uniform(-5, 5))
                        half_x, half_y = footprint_half_m(dims, yaw)
                        # anywhere in its third of the slot and anywhere in the shelf's depth
                        x_room = max(0.0, 0.5 * width - half_x - GAP_M)
                        y_room = max(0.0, 0.5 * (y_hi - y_lo) - half_y)
                        centre = (
                            cx + (2.0 * u[4] - 1.0) * x_room,
                            y_mid + (2.0 * u[5] - 1.0) * y_room,
                            z0 + 0.5 * dims[2],
                        )
                        base_id = place_single(
                            dims,
                            yaw,
                            centre,
                            rng.uniform(0.0, math.pi),
                            u[6],
                            u[7],
                            slot_id,
                            face_id,
                            aisle,
                            side,
                            x0,
                        )
                        if rng.random() >= STACK_PROB:
                            single_items.append(len(items) - 1)
                            continue
                        # a second item on top of this one, if the level leaves room for it
                        v = rng.random(7)
                        room_z = LEVEL_M - LEVEL_CLEARANCE_M - dims[2]
                        if room_z < MIN_ITEM_HEIGHT_M:
                            single_items.append(len(items) - 1)
                            continue
                        top = _mm10(
                            (
                                dims[0] * (0.7 + 0.3 * v[0]),
                                dims[1] * (0.7 + 0.3 * v[1]),
                                MIN_ITEM_HEIGHT_M + v[2] * (min(0.35, room_z) - MIN_ITEM_HEIGHT_M),
                            )
                        )
                        top_yaw = yaw + math.radians(rng.uniform(-5, 5))
                        top_half_x, top_half_y = footprint_half_m(top, top_yaw)
                        top_centre = (
                            centre[0] + (2.0 * v[3] - 1.0) * max(0.0, half_x - top_half_x),
                            centre[1] + (2.0 * v[4] - 1.0) * max(0.0, half_y - top_half_y),
                            z0 + dims[2] + 0.5 * top[2],
                        )
                        place_single(
                            top,
                            top_yaw,
                            top_centre,
                            rng.uniform(0.0, math.pi),
                            v[5],
                            v[6],
                            slot_id,
                            face_id,
                            aisle,
                            side,
                            x0,
                            stacked_on=base_id,
                        )
            # reference tags on every second front upright, low and high
            for b in range(0, n_bays + 1, 2):
                for z in (LEVEL_Z0_M + 0.05, LEVEL_Z0_M + (n_levels - 1) * LEVEL_M + 0.05):
                    n_ref += 1
                    epc = epc_for(code + 0x100, n_ref)
                    xyz = np.array([float(b) * BAY_M, y_face - side * 0.005, z])
                    tags.add(epc, xyz, (0.0, 0.0, 1.0), (0.0, -side, 0.0), face_id)
                    tag_physics(aisle, side, min(float(b), float(n_bays - 1)) * BAY_M)
                    reference_tags.append({"epc": epc, "position_m": [round(float(v), 6) for v in xyz]})

    # misplaced: single-tag items moved to an empty place in another slot
    misplaced: list[str] = []
    n_misplaced = min(int(config.n_misplaced or 0), len(single_items))
    movers = rng.choice(len(single_items), n_misplaced, replace=False) if n_misplaced else []
    free = list(rng.permutation(len(empty_places))) if empty_places else []
    xyz_list = tags.xyz_m

    def move(item: dict) -> bool:
        """Put ``item`` in the first free place of another slot; False when none is left."""
        choice = next((i for i, p in enumerate(free) if empty_places[int(p)][0] != item["slot_id"]), None)
        if choice is None:
            return False
        slot_id, cx, y_mid, z0, face_id, aisle, side = empty_places[int(free.pop(choice))]
        truth = truth_items[item["item_id"]]
        k = truth["_tag"]
        new_centre = np.array([cx, y_mid, z0 + 0.5 * truth["_dims_z"]])
        xyz_list[k] = new_centre + (np.asarray(xyz_list[k]) - np.array(truth["position_m"]))
        tags.face_id[k] = face_id
        tag_physics(aisle, side, float(np.floor(cx)))  # appends the new place's reflectors...
        per_tag_planes[k], lines_xy[k] = per_tag_planes.pop(), lines_xy.pop()  # ...which replace the old
        truth["position_m"] = [round(float(v), 6) for v in new_centre]
        truth["slot_id"] = slot_id
        misplaced.append(item["item_id"])
        return True

    for mover in movers:
        if not move(items[single_items[int(mover)]]):
            break
    # items moved on a later day: their own stream, so the scene before that day, and every
    # scene without them, is the one above draw for draw
    later = np.random.default_rng([int(seed), 4])
    out_of_place = set(misplaced)
    still = [i for i in single_items if items[i]["item_id"] not in out_of_place]
    n_moved = min(int(config.n_moved), len(still))
    moved_later = (
        [items[still[int(i)]] for i in later.choice(len(still), n_moved, replace=False)] if n_moved else []
    )
    free[:] = [free[int(i)] for i in later.permutation(len(free))]
    if int(config.start_day) >= int(config.moved_from_day):
        for item in moved_later:
            if not move(item):
                break
            truth_items[item["item_id"]]["moved_on_day"] = int(config.moved_from_day)
    for truth in truth_items.values():
        truth.pop("_tag", None)
        truth.pop("_dims_z", None)

    n = len(tags.epc)
    planes = np.array(per_tag_planes, dtype=float).reshape(n, 2, 7)
    back_panels = planes[:, 0, 0:6].copy()
    lines = (
        np.array(lines_xy).reshape(n, 2, 2),
        np.broadcast_to([0.0, UPRIGHT_TOP_M], (n, 2, 2)).copy(),
        np.full((n, 2), config.scatterer_rho_m),
    )
    # neighbouring tags on the same face as scatterers (off unless tag_rcs_m2 > 0)
    neighbours = neighbour_scatterers(
        np.array(xyz_list, dtype=float),
        config.tag_rcs_m2,
        NEIGHBOUR_TAGS,
        NEIGHBOUR_RANGE_M,
        np.array(tags.face_id),
    )
    if neighbours is not None:
        lines = tuple(np.concatenate([a, b], axis=1) for a, b in zip(lines, neighbours, strict=True))
    rig = RobotRig(
        (
            AntennaMount(1, False, (0.0, 0.25, 0.75), (0.0, 1.0, 0.0)),
            AntennaMount(2, False, (0.0, 0.25, 1.55), (0.0, 1.0, 0.0)),
        )
    )
    x_end = n_bays * BAY_M + 1.5 if config.track_end_x_m is None else float(config.track_end_x_m)
    if x_end <= -1.5:
        raise InputError(f"override track_end_x_m {x_end} must be past the track's start at x = -1.5 m")
    route = Route.start(-1.5, 0.0)
    for aisle in range(n_aisles):
        y_c = aisle * AISLE_PITCH_M
        route.drive_to(x_end, y_c, config.speed_m_s)
        if len(sides) == 2:
            route.turn_to(np.pi).drive_to(-1.5, y_c, config.speed_m_s)
            if aisle + 1 < n_aisles:
                route.turn_to(0.5 * np.pi).drive_to(-1.5, y_c + AISLE_PITCH_M, config.speed_m_s).turn_to(0.0)
    floor = (np.zeros(3), np.array([0.0, 0.0, 1.0]), config.floor_gamma)
    layout = {
        "site_id": f"sim-{preset}",
        "slots": slots,
        "items": items,
        "reference_tags": reference_tags,
        "surfaces": surveyed_surfaces(config, n_aisles, n_bays, sides, floor),
    }
    return build_scene(
        preset,
        tags,
        faces,
        [floor],
        rig,
        route,
        layout,
        truth_items,
        sorted(misplaced),
        site_id=layout["site_id"],
        route_id="serpentine" if len(sides) == 2 else "A01",
        per_tag_planes=planes,
        back_panels=back_panels,
        lines=lines,
    )
