"""``shelfscan plugins``: installed localization plugins with name, version and parameter schema."""

from __future__ import annotations

import click

from shelfscan.cli.common import emit
from shelfscan.localize.registry import installed


@click.command()
def plugins() -> None:
    """List installed localization plugins (and any that failed to load, on stderr)."""
    registry = installed()
    registry.report_errors()
    emit(registry.describe())
