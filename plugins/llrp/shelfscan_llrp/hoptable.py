"""Carrier frequency of a read, from the reader's own hop table in its capabilities.

A read carries only a channel index; the frequency it stands for depends on the reader's
regulatory region and firmware, so it is looked up in the GET_READER_CAPABILITIES_RESPONSE and
never assumed. LLRP frequencies are in kHz and channel indexes are 1-based.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from shelfscan_llrp.errors import ReaderRefusedError


@dataclass(frozen=True)
class HopTable:
    hop_table_id: int
    frequencies_hz: tuple[float, ...]
    hopping: bool

    def frequency_hz(self, channel_index: int) -> float:
        if not 1 <= channel_index <= len(self.frequencies_hz):
            raise ReaderRefusedError(
                f"reader reported channel index {channel_index}, outside its hop table {self.hop_table_id} "
                f"(1..{len(self.frequencies_hz)})"
            )
        return self.frequencies_hz[channel_index - 1]


def hop_table_from_capabilities(capabilities: dict[str, Any], hop_table_id: int) -> HopTable:
    """The table the ROSpec's RFTransmitter selects, from a decoded capabilities response."""
    try:
        info = capabilities["RegulatoryCapabilities"]["UHFBandCapabilities"]["FrequencyInformation"]
    except KeyError:
        raise ReaderRefusedError("reader capabilities carry no FrequencyInformation (no hop table)") from None
    if info.get("Hopping"):
        tables = info.get("FrequencyHopTable") or []
        if isinstance(tables, dict):
            tables = [tables]
        for table in tables:
            if int(table["HopTableId"]) == hop_table_id:
                return HopTable(hop_table_id, tuple(1000.0 * f for f in table.get("Frequency", [])), True)
        have = ", ".join(str(t["HopTableId"]) for t in tables) or "none"
        raise ReaderRefusedError(f"reader has no hop table {hop_table_id} (it has: {have})")
    fixed = info.get("FixedFrequencyTable")
    if not fixed or not fixed.get("Frequency"):
        raise ReaderRefusedError("reader capabilities carry neither a hop table nor a fixed frequency table")
    # A non-hopping reader (e.g. ETSI fixed channels) indexes its fixed table the same way.
    return HopTable(hop_table_id, tuple(1000.0 * f for f in fixed["Frequency"]), False)
