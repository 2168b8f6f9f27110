"""``shelfscan locate KEY [KEY ...]``: where items are now, as ``GET /v1/locations/{key}`` answers."""

from __future__ import annotations

import click

from shelfscan.cli.common import CliError, emit, engine_for


@click.command()
@click.argument("keys", nargs=-1, required=True)
@click.pass_context
def locate(ctx: click.Context, keys: tuple[str, ...]) -> None:
    """Where items are now, by item id, EPC hex, EPC URI or GS1 Digital Link URI.

    One KEY prints its location (an unknown or never located one is an error); several print
    {"locations": [...], "not_found": [{"id", "reason"}]}, in the order given.
    """
    from shelfscan.db.engine import session_scope
    from shelfscan.inventory.locate import locate_many, parse_keys

    wanted = parse_keys(list(keys), field="KEY")
    engine = engine_for(ctx)
    with session_scope(engine) as session:
        found = locate_many(session, wanted)
    engine.dispose()
    if len(wanted) > 1:
        emit(found)
    elif found["not_found"]:
        raise CliError(found["not_found"][0]["reason"])
    else:
        emit(found["locations"][0])
