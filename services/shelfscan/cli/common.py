"""What every command shares: the database from ``--db`` or the settings, and JSON output."""

from __future__ import annotations

import json
import sys
from typing import Any

import click
from sqlalchemy import Engine

from shelfscan.config import get_settings
from shelfscan.errors import ShelfscanError

CliError = ShelfscanError


def database_url(ctx: click.Context) -> str:
    root = ctx.find_root()
    url = (root.obj or {}).get("db_url") if root.obj else None
    return url or get_settings().database_url


def engine_for(ctx: click.Context) -> Engine:
    """The engine for this command's database, migrated to head if it is new (cli.md)."""
    from shelfscan.db.engine import open_engine

    return open_engine(database_url(ctx))


def emit(value: Any) -> None:
    """Write a machine-readable result to stdout."""
    json.dump(value, sys.stdout, separators=(", ", ": "), default=_default)
    sys.stdout.write("\n")
    sys.stdout.flush()


def _default(value: Any) -> Any:
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if hasattr(value, "isoformat"):
        return value.isoformat()
    raise TypeError(f"cannot encode {type(value).__name__}")


def progress(message: str) -> None:
    """One line of progress on stderr (above any progress bar: ``shelfscan.observability.progress``)."""
    from shelfscan.observability.progress import board

    board().say(message)
