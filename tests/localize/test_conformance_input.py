"""The conformance suite's "input untouched" check, which reuses the noiseless run's input."""

import pytest
from shelfscan.localize.conformance import check_localizer
from shelfscan.localize.registry import installed


def _scribbling(base: type) -> type:
    """``base``, except that after localizing it changes one phase of the reads it was given."""

    class Scribbling(base):  # type: ignore[misc, valid-type]
        def localize(self, data, params, progress=None):  # type: ignore[no-untyped-def]
            result = super().localize(data, params)
            data.groups[0].phase_rad[0] += 1.0
            return result

    return Scribbling


def test_a_plugin_that_changes_its_reads_in_place_fails_input_untouched():
    mrl = installed().get("mrl").cls
    with pytest.raises(AssertionError, match="modified the reads of .* in place"):
        check_localizer(_scribbling(mrl))
