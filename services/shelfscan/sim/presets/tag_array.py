"""3DLoc's tagged box: three tag arrays on three mutually orthogonal faces, each along its own axis.

Array ``A`` lies on the item's ``+x`` face along item ``y``, ``B`` on ``+y`` along ``z``, ``C`` on
``+z`` along ``x`` (3DLoc Sec. V-B: "three sets of tag arrays along mutually orthogonal directions
on three mutually orthogonal surfaces"). Adjacent tags have opposite orientations ("two adjacent tags
are deployed with opposite orientations"), so the dipole axis alternates sign along an array.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: array name -> (face axis, axis the array runs along, dipole axis), item-frame indices
_ARRAYS = {"A": (0, 1, 2), "B": (1, 2, 0), "C": (2, 0, 1)}


@dataclass(frozen=True)
class ArrayTag:
    array: str
    index: int
    offset_m: np.ndarray
    axis: np.ndarray
    face_normal: np.ndarray


def array_tags(dims_m: np.ndarray, spacing_m: float, tags_per_array: int) -> list[ArrayTag]:
    """The tags of one box in the item frame, centred on their faces, ``spacing_m`` apart."""
    out = []
    for name, (face, along, dipole) in _ARRAYS.items():
        for k in range(tags_per_array):
            offset = np.zeros(3)
            offset[face] = 0.5 * dims_m[face]
            offset[along] = (k - 0.5 * (tags_per_array - 1)) * spacing_m
            axis = np.zeros(3)
            axis[dipole] = 1.0 if k % 2 == 0 else -1.0
            normal = np.zeros(3)
            normal[face] = 1.0
            out.append(ArrayTag(name, k, offset, axis, normal))
    return out


def layout_tag(epc: str, tag: ArrayTag) -> dict:
    return {
        "epc": epc,
        "offset_m": [round(float(v), 6) for v in tag.offset_m],
        "axis": [int(v) for v in tag.axis],
        "array": tag.array,
        "index": tag.index,
    }
