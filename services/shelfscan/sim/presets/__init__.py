"""The named simulation presets: each sets its config defaults and builds its scene."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from shelfscan.errors import InputError
from shelfscan.sim.config import SimConfig
from shelfscan.sim.presets import adarf, mrl, shelving, threedloc
from shelfscan.sim.scene import Scene


@dataclass(frozen=True)
class Preset:
    name: str
    summary: str
    defaults: Callable[[SimConfig], SimConfig]
    build: Callable[[SimConfig, np.random.Generator, int], Scene]


def _preset(name: str, module, summary: str, with_name: bool = False, with_seed: bool = False) -> Preset:  # type: ignore[no-untyped-def]
    def defaults(config: SimConfig) -> SimConfig:
        return module.defaults(name, config) if with_name else module.defaults(config)

    def build(config: SimConfig, rng: np.random.Generator, seed: int) -> Scene:
        return module.build(name, config, rng, seed) if with_seed else module.build(name, config, rng)

    return Preset(name, summary, defaults, build)


PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        _preset(
            "mrl-2d", mrl, "MRL Sec. 4.3: one antenna, tags in its plane 0.6-1.6 m away, 0.1 m/s, 920.625 MHz"
        ),
        _preset("mrl-3d", mrl, "MRL Sec. 4.4: two antennas stacked 0.7 m apart, 0.1 m/s, 920.625 MHz"),
        _preset(
            "3dloc-free",
            threedloc,
            "3DLoc Sec. V: tag-array box(es), vertical then horizontal sweep, free space",
        ),
        _preset(
            "3dloc-multipath",
            threedloc,
            "3DLoc Sec. V in a multipath room (floor, metal wall, poles) calibrated on the paper's hologram baseline",
        ),
        _preset(
            "3dloc-metal-wall",
            threedloc,
            "3DLoc Sec. V in a harsh room: metal wall 0.5-0.9 m behind the boxes, a pole in front of them",
        ),
        _preset(
            "adarf",
            adarf,
            "AdaRF data set 1: one antenna stopping 50 times along 1 m, three tags 0.51-0.88 m deep, 8 channels",
            with_seed=True,
        ),
        _preset(
            "aisle",
            shelving,
            "one warehouse aisle face: bays, levels, items, boxes, reference tags, FCC hopping",
            with_name=True,
            with_seed=True,
        ),
        _preset(
            "warehouse",
            shelving,
            "many aisles, both faces: about 10^5 items and 10^7 reads",
            with_name=True,
            with_seed=True,
        ),
    )
}


def get_preset(name: str) -> Preset:
    if name not in PRESETS:
        raise InputError(f"unknown preset {name!r}; presets: {', '.join(PRESETS)}")
    return PRESETS[name]
