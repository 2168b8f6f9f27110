"""The efficiency factor: how far ``auto``'s errors stand above the Cramér-Rao bound, as measured.

``efficiency.json`` beside this module holds the measurements of
``tests/benchmarks/bench_planning_efficiency.py`` (never on ``aisle`` or ``warehouse``, where the
plan's predictions are checked) and which one each frequency regime uses: ``fixed`` (one carrier)
or ``hopping`` (any plan with several channels), and the plugin whose factor it takes (the method
``auto`` runs for such a rig; none: every located tag pooled). A plan names the measurement it used.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib.resources import files
from typing import Any

from shelfscan.errors import InputError


@dataclass(frozen=True)
class Efficiency:
    factor: float
    #: where it came from: the stored measurement's label, presets, seeds and command, or "given"
    source: dict[str, Any] = field(default_factory=dict)


def regime(plan: str) -> str:
    return "fixed" if plan == "fixed" else "hopping"


def stored() -> dict[str, Any]:
    return json.loads(files("shelfscan.planning").joinpath("efficiency.json").read_text())


def efficiency_for(plan: str, given: float | None = None) -> Efficiency:
    """The factor for a frequency plan's regime, or ``given`` (the user's own measurement)."""
    if given is not None:
        if not given > 0:
            raise InputError(f"--efficiency {given}: must be > 0")
        return Efficiency(float(given), {"label": "given on the command line"})
    data = stored()
    name = regime(plan)
    choice = data["regimes"][name]
    m = data["measurements"][choice["measurement"]]
    plugin = choice.get("plugin")
    factor = m["per_plugin"][plugin]["eta"] if plugin else m["factor"]
    keys = ("presets", "seeds", "overrides", "command", "measured", "definition")
    source = {"label": choice["measurement"], "regime": name, "plugin": plugin, **{k: m[k] for k in keys}}
    return Efficiency(float(factor), source)
