"""What a pass source (MCAP, CSV) hands the store: one chunk of placed reads, in file order."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Batch:
    """Placed reads of one chunk plus the count of reads of that chunk that could not be placed.

    ``columns`` holds every :data:`shelfscan.passes.table.COLUMNS` column except ``epc``, whose
    values are ``epcs[epc_index]`` (distinct, upper-cased EPCs of the chunk), so the store interns
    each EPC once per chunk instead of once per read.
    """

    columns: dict[str, np.ndarray]
    epcs: list[str]
    epc_index: np.ndarray
    rejected: Counter[str] = field(default_factory=Counter)
    #: Time span of every read in the chunk, placed or not (the pass's span when none is placed).
    t_min_s: float | None = None
    t_max_s: float | None = None

    def __len__(self) -> int:
        return int(self.epc_index.shape[0])
