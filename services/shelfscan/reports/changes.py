"""What changed between two nights' reports: items newly listed, no longer listed, and those whose
listing moved from one section (misplaced, needs a look) to the other."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


def _sections(rows: Sequence[dict[str, Any]], uncertain: Sequence[dict[str, Any]] | None) -> dict[str, str]:
    out = {r["item_id"]: "uncertain" for r in uncertain or ()}
    out.update({r["item_id"]: "misplaced" for r in rows})
    return out


def report_changes(
    rows: Sequence[dict[str, Any]],
    uncertain: Sequence[dict[str, Any]] | None,
    before_rows: Sequence[dict[str, Any]],
    before_uncertain: Sequence[dict[str, Any]] | None,
) -> dict[str, list[dict[str, str | None]]]:
    """``{"new": [...], "resolved": [...], "changed": [...], "unchanged": [...]}``, each entry
    ``{"item_id", "status", "status_before"}`` (status ``misplaced`` or ``uncertain``; null where
    the item is not listed), sorted by item id."""
    now, before = _sections(rows, uncertain), _sections(before_rows, before_uncertain)
    out: dict[str, list[dict[str, str | None]]] = {"new": [], "resolved": [], "changed": [], "unchanged": []}
    for item_id in sorted(now.keys() | before.keys()):
        status, status_before = now.get(item_id), before.get(item_id)
        if status_before is None:
            kind = "new"
        elif status is None:
            kind = "resolved"
        elif status != status_before:
            kind = "changed"
        else:
            kind = "unchanged"
        out[kind].append({"item_id": item_id, "status": status, "status_before": status_before})
    return out
