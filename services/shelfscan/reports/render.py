"""The misplacement and "needs a look" reports as CSV and as readable HTML pages with a plan view
of the aisle."""

from __future__ import annotations

import csv
import html
import io
from collections.abc import Sequence
from typing import Any

#: formats.md section 4, in this order, then the slot decision's additions.
ROW_FIELDS = (
    "item_id",
    "assigned_slot_id",
    "observed_slot_id",
    "position_m",
    "distance_m",
    "confidence",
    "pass_id",
    "most_probable_slot_id",
    "slot_probabilities",
)
#: An uncertain item's row: a misplacement row, P(assigned), how many passes and why.
UNCERTAIN_FIELDS = (*ROW_FIELDS, "p_assigned", "passes_fused", "reason")


def report_rows(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Just the report fields of formats.md section 4 (the service keeps more per row)."""
    return [{k: r.get(k) for k in ROW_FIELDS} for r in rows]


def uncertain_report_rows(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: r.get(k) for k in UNCERTAIN_FIELDS} for r in rows]


def probabilities_text(probabilities: dict[str, float] | None) -> str:
    """``A01-B03-L3:0.5500;A01-B03-L2:0.4100``, most probable first: a slot map in one CSV cell."""
    if not probabilities:
        return ""
    ordered = sorted(probabilities.items(), key=lambda sp: (-sp[1], sp[0]))
    return ";".join(f"{slot}:{p:.4f}" for slot, p in ordered)


def _num(value: float | None, digits: int = 4) -> str:
    return "" if value is None else f"{value:.{digits}f}"


def to_csv(rows: Sequence[dict[str, Any]], *, uncertain: bool = False, status_column: bool = False) -> str:
    """One line per row; ``uncertain`` adds the columns ``p_assigned``, ``passes_fused``, ``reason``;
    ``status_column`` puts each row's ``status`` first (for a list that mixes both reports)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    header = [
        "item_id",
        "assigned_slot_id",
        "observed_slot_id",
        "x_m",
        "y_m",
        "z_m",
        "distance_m",
        "confidence",
        "pass_id",
        "most_probable_slot_id",
        "slot_probabilities",
    ]
    header += ["p_assigned", "passes_fused", "reason"] if uncertain else []
    writer.writerow((["status"] if status_column else []) + header)
    for r in rows:
        x, y, z = r["position_m"]
        line = [
            r["item_id"],
            r["assigned_slot_id"] or "",
            r["observed_slot_id"] or "",
            f"{x:.4f}",
            f"{y:.4f}",
            f"{z:.4f}",
            _num(r["distance_m"]),
            _num(r["confidence"]),
            r["pass_id"],
            r.get("most_probable_slot_id") or "",
            probabilities_text(r.get("slot_probabilities")),
        ]
        if uncertain:
            line += [_num(r.get("p_assigned")), r.get("passes_fused") or "", r.get("reason") or ""]
        writer.writerow(([r.get("status") or ""] if status_column else []) + line)
    return out.getvalue()


def _misplaced_table(rows: Sequence[dict[str, Any]]) -> str:
    esc = html.escape
    body = "\n".join(
        f"<tr><td>{esc(r['item_id'])}</td><td>{esc(r['assigned_slot_id'] or '')}</td>"
        f"<td>{esc(r['observed_slot_id'] or '—')}</td><td>{esc(r.get('most_probable_slot_id') or '—')}</td>"
        f"<td>{', '.join(f'{v:.2f}' for v in r['position_m'])}</td><td>{_num(r['distance_m'], 3)}</td>"
        f"<td>{_num(r['confidence'], 2)}</td><td>{esc(r['pass_id'])}</td></tr>"
        for r in rows
    )
    return f"""<table><thead><tr><th>item</th><th>assigned slot</th><th>observed slot</th>
<th>most probable slot</th><th>position (m)</th><th>distance (m)</th><th>confidence</th><th>pass</th></tr></thead>
<tbody>
{body}
</tbody></table>"""


def _uncertain_table(rows: Sequence[dict[str, Any]]) -> str:
    esc = html.escape
    body = "\n".join(
        f"<tr><td>{esc(r['item_id'])}</td><td>{esc(r['assigned_slot_id'] or '')}</td>"
        f"<td>{_num(r.get('p_assigned'), 2)}</td><td>{esc(r.get('most_probable_slot_id') or '—')}</td>"
        f"<td>{esc(probabilities_text(r.get('slot_probabilities')).replace(';', ', '))}</td>"
        f"<td>{esc(r.get('reason') or '')}</td><td>{esc(r['pass_id'])}</td></tr>"
        for r in rows
    )
    return f"""<table><thead><tr><th>item</th><th>assigned slot</th><th>P(assigned)</th>
<th>most probable slot</th><th>slot probabilities</th><th>why</th><th>pass</th></tr></thead>
<tbody>
{body}
</tbody></table>"""


def _page(title: str, body: str) -> str:
    esc = html.escape
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{esc(title)}</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 2em; color: #222; }}
table {{ border-collapse: collapse; margin-top: 1em; }}
td, th {{ border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: left; }}
th {{ background: #f3f3f3; }}
.legend span {{ margin-right: 1.5em; }}
svg {{ border: 1px solid #ddd; background: #fcfcfc; max-width: 100%; height: auto; }}
</style></head><body>
<h1>{esc(title)}</h1>
{body}
</body></html>
"""


_LEGEND = (
    '<p class="legend"><span>&#9632; assigned slot</span>'
    '<span style="color:#c0392b">&#9679; observed position</span></p>'
)


def to_html(
    rows: Sequence[dict[str, Any]],
    slots: Sequence[dict[str, Any]],
    *,
    title: str,
    uncertain: Sequence[dict[str, Any]] | None = None,
    coverage: dict[str, Any] | None = None,
) -> str:
    """A page with an SVG plan (top view, map x to the right, map y up) and the table of rows;
    with ``uncertain``, a "needs a look" section for the items the passes could not decide; with
    ``coverage`` (a night's, ``reports.coverage``), the share of the site covered, the uncovered
    slots and the items missing, unread and not covered.

    Each misplaced item is drawn at its assigned slot's centre (square) and at its observed
    position (dot), joined by a line.
    """
    body = f"<p>{len(rows)} misplaced item(s).</p>\n{_LEGEND}\n{_plan(rows, slots)}\n{_misplaced_table(rows)}"
    if uncertain is not None:
        body += (
            f'\n<h2 id="needs-a-look">Needs a look</h2>\n<p>{len(uncertain)} item(s) the passes could not '
            "place with confidence: neither clearly in their assigned slot nor clearly elsewhere.</p>\n"
            f"{_uncertain_table(uncertain)}"
        )
    if coverage is not None:
        body += "\n" + coverage_html(coverage)
    return _page(title, body)


def coverage_html(coverage: dict[str, Any]) -> str:
    """The coverage section: share covered, uncovered slots, and the items it leaves unsettled."""
    share = coverage["share_covered"]
    lines = [
        '<h2 id="coverage">Coverage</h2>',
        f"<p>{coverage['slots_covered']} of {coverage['slots']} slot(s) covered"
        + (f" ({100 * share:.1f} % of the site)" if share is not None else "")
        + f" by {len(coverage['passes'])} pass(es).</p>",
    ]
    if coverage["slots_not_covered"]:
        ids = ", ".join(html.escape(s) for s in coverage["slots_not_covered"])
        lines.append(f'<p id="not-covered">Not covered: {ids}</p>')
    if coverage["suspicious"]:
        ids = ", ".join(html.escape(s) for s in coverage["suspicious"])
        lines.append(f'<p id="suspicious">Covered, but nothing around them was read (check): {ids}</p>')
    rows = [
        (state, item)
        for state, key in (
            ("missing", "items_missing"),
            ("unread", "items_unread"),
            ("not covered", "items_not_covered"),
        )
        for item in coverage[key]
    ]
    if rows:
        lines.append(
            '<table id="coverage-items"><thead><tr><th>item</th><th>status</th><th>assigned slot</th>'
            "<th>unread passes</th></tr></thead><tbody>"
        )
        lines += [
            f"<tr><td>{html.escape(item['item_id'])}</td><td>{state}</td>"
            f"<td>{html.escape(item['assigned_slot_id'])}</td><td>{item['unread_passes']}</td></tr>"
            for state, item in rows
        ]
        lines.append("</tbody></table>")
    return "\n".join(lines)


def uncertain_html(rows: Sequence[dict[str, Any]], slots: Sequence[dict[str, Any]], *, title: str) -> str:
    """The "needs a look" page: the plan with each uncertain item, and why each needs a look."""
    body = (
        f"<p>{len(rows)} item(s) need a look: the passes could not place them in or out of their "
        f"assigned slot with confidence.</p>\n{_LEGEND}\n{_plan(rows, slots)}\n{_uncertain_table(rows)}"
    )
    return _page(title, body)


def _plan(rows: Sequence[dict[str, Any]], slots: Sequence[dict[str, Any]]) -> str:
    by_id = {s["slot_id"]: s for s in slots}
    xs = [v for s in slots for v in (s["min_m"][0], s["max_m"][0])] + [r["position_m"][0] for r in rows]
    ys = [v for s in slots for v in (s["min_m"][1], s["max_m"][1])] + [r["position_m"][1] for r in rows]
    if not xs:
        return "<p>(no slots in the layout)</p>"
    pad = 0.5
    x0, x1, y0, y1 = min(xs) - pad, max(xs) + pad, min(ys) - pad, max(ys) + pad
    width_px = 1000.0
    scale = width_px / max(x1 - x0, 1e-6)
    height_px = max((y1 - y0) * scale, 120.0)

    def px(x: float, y: float) -> tuple[float, float]:
        return (x - x0) * scale, height_px - (y - y0) * scale

    parts = [
        (
            f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width_px:.0f} {height_px:.0f}" '
            f'width="{width_px:.0f}" height="{height_px:.0f}" role="img" aria-label="plan view">'
        )
    ]
    seen = set()
    for s in slots:
        key = (
            round(s["min_m"][0], 3),
            round(s["min_m"][1], 3),
            round(s["max_m"][0], 3),
            round(s["max_m"][1], 3),
        )
        if key in seen:  # slots stacked on levels share one footprint
            continue
        seen.add(key)
        ax, ay = px(s["min_m"][0], s["max_m"][1])
        w, h = (s["max_m"][0] - s["min_m"][0]) * scale, (s["max_m"][1] - s["min_m"][1]) * scale
        parts.append(
            f'<rect x="{ax:.1f}" y="{ay:.1f}" width="{w:.1f}" height="{h:.1f}" fill="none" stroke="#bbb"/>'
        )
    for r in rows:
        ox, oy = px(r["position_m"][0], r["position_m"][1])
        slot = by_id.get(r["assigned_slot_id"])
        label = html.escape(r["item_id"])
        if slot is not None:
            cx = (slot["min_m"][0] + slot["max_m"][0]) / 2
            cy = (slot["min_m"][1] + slot["max_m"][1]) / 2
            sx, sy = px(cx, cy)
            parts.append(
                f'<line x1="{sx:.1f}" y1="{sy:.1f}" x2="{ox:.1f}" y2="{oy:.1f}" stroke="#c0392b" stroke-dasharray="4 3"/>'
            )
            parts.append(
                f'<rect x="{sx - 4:.1f}" y="{sy - 4:.1f}" width="8" height="8" fill="#222"><title>{label}: assigned '
                f"{html.escape(r['assigned_slot_id'])}</title></rect>"
            )
        parts.append(
            f'<circle cx="{ox:.1f}" cy="{oy:.1f}" r="5" fill="#c0392b"><title>{label}: observed</title></circle>'
        )
        parts.append(f'<text x="{ox + 7:.1f}" y="{oy - 7:.1f}" font-size="11">{label}</text>')
    parts.append("</svg>")
    return "\n".join(parts)
