"""``shelfscan plan --layout layout.json --rig rig.json``: what a rig can see before it drives.

Per slot: the sigma a pass can expect (the Cramér-Rao bound of the rig's expected reads, times the
efficiency the benchmarks measured), whether a misplacement to a neighbouring slot would be
flagged, and, when some slot is not decidable, the slower speed or the added antenna height that
would make every one decidable. A table by default, the JSON document with ``--json``
(docs/planning.md). Reads no database.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import click

from shelfscan.cli.common import emit, progress


def _cm(values: tuple[float, float, float]) -> str:
    return " / ".join("-" if not math.isfinite(v) else f"{100 * v:.1f}" for v in values)


@click.command("plan")
@click.option("--layout", "layout_file", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option("--rig", "rig_file", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option("--json", "as_json", is_flag=True, help="Print the plan as JSON instead of a table.")
@click.option(
    "--efficiency",
    type=float,
    default=None,
    help="Efficiency factor (error / bound) to use instead of the stored measurement.",
)
@click.option("--no-suggest", is_flag=True, help="Skip the search for a speed or antenna height.")
def plan(
    layout_file: Path, rig_file: Path, as_json: bool, efficiency: float | None, no_suggest: bool
) -> None:
    """Predict per-slot sigma and misplacement detection of a rig over a site's slots."""
    from shelfscan.planning.rig import parse_rig
    from shelfscan.planning.service import plan_document, plan_site, suggest
    from shelfscan.sites.layout import parse_layout

    layout = parse_layout(layout_file, source_name=layout_file.name)
    rig = parse_rig(rig_file, source_name=rig_file.name)
    progress(f"plan: {len(layout.slots)} slots, {len(rig.route)} legs")
    result = plan_site(layout, rig, efficiency)
    suggestions = [] if no_suggest else suggest(layout, rig, result, progress)
    document = plan_document(layout, rig, result, suggestions)
    if as_json:
        emit(document)
        return
    _table(document)


def _table(doc: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    eff = doc["efficiency"]
    table = Table(
        title=f"{doc['site_id']}: rig {doc['rig_id'] or '-'} at {doc['speed_m_s']} m/s, {doc['frequency_plan']}",
        caption=(
            f"sigma = {eff['factor']:.3g} x expected CRLB (efficiency: {eff.get('label', '-')}); worst neighbour: "
            "the chance a misplacement there is flagged; false flag: the chance an item in place is flagged"
        ),
    )
    for name in (
        "slot",
        "sigma x / y / z (cm)",
        "CRLB x / y / z (cm)",
        "reads/tag",
        "worst neighbour",
        "false flag",
        "decidable",
    ):
        table.add_column(name, justify="left" if name in ("slot", "worst neighbour") else "right")
    for s in doc["slots"]:
        sigma = tuple(math.inf if v is None else v for v in s["sigma_m"])
        crlb = tuple(math.inf if v is None else v for v in s["crlb_m"])
        worst = min(s["neighbours"], key=lambda n: n["detection_probability"], default=None)
        table.add_row(
            s["slot_id"],
            _cm(sigma),
            _cm(crlb),
            f"{s['reads_per_tag']:.0f}",
            "-" if worst is None else f"{worst['slot_id']} ({worst['detection_probability']:.2f})",
            f"{s['false_flag_probability']:.2f}",
            "yes" if s["decidable"] else "NO",
        )
    console = Console(file=sys.stdout, width=None if sys.stdout.isatty() else 140)
    console.print(table)
    summary = doc["summary"]
    console.print(f"{summary['decidable']} of {summary['slots']} slots decidable")
    for s in doc["suggestions"]:
        what = "speed" if s["kind"] == "speed" else "added antenna height"
        unit = "m/s" if s["kind"] == "speed" else "m"
        if s["value"] is None:
            tried = ", ".join(f"{v:g}" for v in s["tried"])
            console.print(f"no {what} on the grid makes every slot decidable (tried {tried} {unit})")
        else:
            console.print(f"{what} {s['value']:g} {unit} makes every slot decidable")
