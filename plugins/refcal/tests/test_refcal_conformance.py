"""The core's conformance suite on its ``stacked`` scene, which has no reference tags: refcal passes it
through its self-calibration (and per-channel groups before that), with default parameters."""

from shelfscan.localize.conformance import check_localizer
from shelfscan_refcal.plugin import RefcalLocalizer


def test_refcal_passes_the_conformance_suite():
    passed = check_localizer(RefcalLocalizer)
    assert "noiseless recovery" in passed and "degenerate input" in passed
