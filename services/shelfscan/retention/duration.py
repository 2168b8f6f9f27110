"""Ages written the way operators write them: ``30d``, ``12h``, ``2w``."""

from __future__ import annotations

import re
from datetime import timedelta

from shelfscan.errors import InputError

_UNITS = {"s": "seconds", "m": "minutes", "h": "hours", "d": "days", "w": "weeks"}
_PATTERN = re.compile(r"^\s*(\d+)\s*([smhdw])\s*$")


def parse_age(text: str, *, what: str = "--older-than") -> timedelta:
    """``"30d"`` -> 30 days. A bare number is refused: "30" could mean days or seconds."""
    match = _PATTERN.match(text or "")
    if match is None:
        raise InputError(
            f"{what} {text!r} is not an age: write a whole number and a unit, one of "
            "s, m, h, d, w (for example 30d)"
        )
    amount, unit = int(match.group(1)), match.group(2)
    return timedelta(**{_UNITS[unit]: amount})
