"""The pass simulator: robot passes with known ground truth (docs/simulator.md).

``simulate(preset, seed, **overrides)`` returns a :class:`SimulatedPass` in memory;
``write_pass(sim, out_dir)`` writes pass.mcap, pass.csv, layout.json and truth.json;
``shelfscan.sim.crlb.position_crlb_m`` is the Cramér-Rao bound benchmarks report beside each method.
"""

from shelfscan.sim.config import SimConfig
from shelfscan.sim.presets import PRESETS
from shelfscan.sim.result import SimulatedPass
from shelfscan.sim.run import preset_config, simulate
from shelfscan.sim.writer import write_pass

__all__ = ["PRESETS", "SimConfig", "SimulatedPass", "preset_config", "simulate", "write_pass"]
