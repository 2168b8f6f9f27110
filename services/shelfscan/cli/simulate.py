"""``shelfscan simulate PRESET --seed N --out DIR``: a simulated pass with its ground truth."""

from __future__ import annotations

import time

import click

from shelfscan.cli.common import emit, progress
from shelfscan.errors import InputError


@click.command("simulate")
@click.argument("preset")
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed; same seed, same files.")
@click.option(
    "--out", "out_dir", type=click.Path(file_okay=False), required=True, help="Directory for the files."
)
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override a simulator setting (docs/simulator.md), e.g. --set n_boxes=5 --set multipath=false.",
)
@click.option("--no-mcap", is_flag=True, help="Skip pass.mcap.")
@click.option("--no-csv", is_flag=True, help="Skip pass.csv.")
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=None,
    help="Processes simulating inventory rounds at once [default: the CPUs this process may use]; "
    "the pass is the same for any number.",
)
def simulate(
    preset: str,
    seed: int,
    out_dir: str,
    overrides: tuple[str, ...],
    no_mcap: bool,
    no_csv: bool,
    workers: int | None,
) -> None:
    """Simulate a robot pass of PRESET and write pass.mcap, pass.csv, layout.json and truth.json."""
    from shelfscan.ingest.parse_process import usable_cores
    from shelfscan.observability.progress import board
    from shelfscan.sim import PRESETS, write_pass
    from shelfscan.sim import simulate as run
    from shelfscan.sim.config import parse_override

    if preset not in PRESETS:
        raise InputError(f"unknown preset {preset!r}; presets: {', '.join(PRESETS)}")
    settings = dict(parse_override(text) for text in overrides)
    # plain lines only for the big preset (the others take seconds); a bar on a terminal for all
    big = preset == "warehouse"
    bar = board().is_terminal()
    workers = workers or usable_cores()
    started = time.perf_counter()
    if big:  # the scene is built before the first chunk counts: say what the wait is
        progress(f"simulate {preset}: building the scene, then the inventory rounds in {workers} processes")
    with board().task(f"simulate {preset}", unit="chunks of inventory rounds", lines=big) as task:
        sim = run(preset, seed, progress=task, workers=workers, **settings)
    if big:
        progress(f"simulate {preset}: {sim.n_reads} reads generated in {time.perf_counter() - started:.1f} s")
    paths = write_pass(
        sim, out_dir, mcap=not no_mcap, csv=not no_csv, progress=board() if big or bar else None
    )
    items = sim.layout["items"]
    emit(
        {
            "preset": preset,
            "seed": seed,
            "pass_id": sim.pass_id,
            "files": {name: str(path) for name, path in paths.items()},
            "reads": sim.n_reads,
            "tags": len(sim.truth["tags"]),
            "items": len(items),
            "reference_tags": len(sim.layout.get("reference_tags", [])),
            "misplaced": len(sim.truth["misplaced"]),
        }
    )
