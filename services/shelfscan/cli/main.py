"""The ``shelfscan`` command (spec/cli.md).

Each command lives in its own module under ``shelfscan.cli``; third-party distributions (the LLRP
collector) add commands through the ``shelfscan.commands`` entry-point group, so the core never
imports them by name.
"""

from __future__ import annotations

import errno
import importlib
import sys
from importlib.metadata import entry_points

import click
from sqlalchemy.exc import OperationalError

from shelfscan.cli.common import CliError

#: (module, attribute) of every built-in command, in help order.
BUILTIN_COMMANDS: tuple[tuple[str, str], ...] = (
    ("shelfscan.cli.db", "migrate"),
    ("shelfscan.cli.layout", "layout"),
    ("shelfscan.cli.ingest", "ingest"),
    ("shelfscan.cli.simulate", "simulate"),
    ("shelfscan.cli.plan", "plan"),
    ("shelfscan.cli.localize", "localize"),
    ("shelfscan.cli.positions", "positions"),
    ("shelfscan.cli.positions", "tags"),
    ("shelfscan.cli.locate", "locate"),
    ("shelfscan.cli.report", "report"),
    ("shelfscan.cli.export", "export"),
    ("shelfscan.cli.plugins", "plugins"),
    ("shelfscan.cli.serve", "serve"),
    ("shelfscan.cli.serve", "worker"),
    ("shelfscan.cli.serve", "nightly"),
    ("shelfscan.cli.demo", "demo"),
    ("shelfscan.cli.token", "token"),
    ("shelfscan.cli.prune", "prune"),
    ("shelfscan.cli.export", "export"),
)

COMMANDS_GROUP = "shelfscan.commands"


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.option(
    "--db",
    "db_url",
    envvar=None,
    default=None,
    help="SQLAlchemy database URL (overrides SHELFSCAN_DATABASE_URL).",
)
@click.version_option(package_name="shelfscan")
@click.pass_context
def cli(ctx: click.Context, db_url: str | None) -> None:
    """shelfscan: RFID shelf scans to 3D item positions."""
    ctx.obj = {"db_url": db_url}


def _register() -> None:
    for module_name, attr in BUILTIN_COMMANDS:
        cli.add_command(getattr(importlib.import_module(module_name), attr))
    for ep in sorted(entry_points(group=COMMANDS_GROUP), key=lambda e: e.name):
        if ep.name in cli.commands:
            raise SystemExit(
                f"shelfscan: command {ep.name!r} from {ep.value} clashes with a built-in command"
            )
        try:
            cli.add_command(ep.load(), ep.name)
        except Exception as exc:  # a broken add-on must not take the whole CLI down
            print(
                f"shelfscan: warning: command {ep.name!r} ({ep.value}) failed to load: {exc}", file=sys.stderr
            )


_register()


def main() -> None:
    from pydantic import ValidationError

    try:
        cli.main(standalone_mode=False)
    except CliError as exc:
        print(f"shelfscan: error: {exc}", file=sys.stderr)
        sys.exit(exc.exit_code)
    except ValidationError as exc:  # a bad SHELFSCAN_* setting: name the variable, not a traceback
        if exc.title != "Settings":
            raise
        print(f"shelfscan: error: settings: {settings_problems(exc)}", file=sys.stderr)
        sys.exit(2)
    except click.exceptions.Abort:
        print("shelfscan: aborted", file=sys.stderr)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except OperationalError as exc:
        # the database itself failed (full disk, lost server): its transaction was rolled back
        print(f"shelfscan: error: database: {_first_line(exc.orig)}; nothing was changed", file=sys.stderr)
        sys.exit(1)
    except OSError as exc:
        if exc.errno not in (errno.ENOSPC, errno.EDQUOT):
            raise
        print(f"shelfscan: error: {exc.strerror}: {exc.filename or ''}; nothing was changed", file=sys.stderr)
        sys.exit(1)


def _first_line(error: object) -> str:
    return str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__


def settings_problems(exc) -> str:  # type: ignore[no-untyped-def]
    """``SHELFSCAN_X: message`` per invalid setting, in one line."""
    parts = []
    for error in exc.errors():
        where = "".join(f"SHELFSCAN_{str(loc).upper()}" for loc in error["loc"][:1])
        message = error["msg"].removeprefix("Value error, ")
        parts.append(f"{where}: {message}" if where else message)
    return "; ".join(parts)


if __name__ == "__main__":
    main()
