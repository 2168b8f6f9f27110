"""The core's conformance suite, on the scenes the hologram handles: 2D, stacked 3D, raster arrays."""

import pytest

from shelfscan.localize.conformance import check_localizer
from shelfscan_hologram.plugin import HologramLocalizer


@pytest.mark.parametrize("scene", ["single", "stacked", "raster-arrays"])
def test_hologram_passes_the_conformance_suite(scene):
    passed = check_localizer(HologramLocalizer, scene=scene)
    assert "noiseless recovery" in passed and "degenerate input" in passed
