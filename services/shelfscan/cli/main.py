"""The ``shelfscan`` command (spec/cli.md).

Each command lives in its own module under ``shelfscan.cli``; third-party distributions (the LLRP
collector) add commands through the ``shelfscan.commands`` entry-point group, so the core never
imports them by name.
"""

from __future__ import annotations

import errno
import importlib
import sys
from importlib.metadata import EntryPoint, entry_points

import click
from sqlalchemy.exc import OperationalError

from shelfscan.cli.common import CliError

#: name -> (module, attribute) of every built-in command, in help order.
BUILTIN_COMMANDS: dict[str, tuple[str, str]] = {
    "migrate": ("shelfscan.cli.db", "migrate"),
    "layout": ("shelfscan.cli.layout", "layout"),
    "ingest": ("shelfscan.cli.ingest", "ingest"),
    "simulate": ("shelfscan.cli.simulate", "simulate"),
    "plan": ("shelfscan.cli.plan", "plan"),
    "localize": ("shelfscan.cli.localize", "localize"),
    "positions": ("shelfscan.cli.positions", "positions"),
    "tags": ("shelfscan.cli.positions", "tags"),
    "locate": ("shelfscan.cli.locate", "locate"),
    "report": ("shelfscan.cli.report", "report"),
    "coverage": ("shelfscan.cli.coverage", "coverage"),
    "export": ("shelfscan.cli.export", "export"),
    "plugins": ("shelfscan.cli.plugins", "plugins"),
    "serve": ("shelfscan.cli.serve", "serve"),
    "worker": ("shelfscan.cli.serve", "worker"),
    "nightly": ("shelfscan.cli.serve", "nightly"),
    "demo": ("shelfscan.cli.demo", "demo"),
    "token": ("shelfscan.cli.token", "token"),
    "prune": ("shelfscan.cli.prune", "prune"),
}

COMMANDS_GROUP = "shelfscan.commands"


class LazyGroup(click.Group):
    """A group that imports a command's module only when that command runs (or help lists it).

    Every command pulls in its own stack (numpy and the localizers, the API server, alembic, an
    HTTP client); importing them all cost each call about 2 s before it did anything.
    """

    def __init__(self, *args, **kwargs) -> None:  # type: ignore[no-untyped-def]
        super().__init__(*args, **kwargs)
        self._add_ons: dict[str, EntryPoint] | None = None

    def add_ons(self) -> dict[str, EntryPoint]:
        """Third-party commands by name; a name taken by a built-in command is refused."""
        if self._add_ons is None:
            found = {ep.name: ep for ep in entry_points(group=COMMANDS_GROUP)}
            for name, ep in found.items():
                if name in BUILTIN_COMMANDS:
                    raise SystemExit(
                        f"shelfscan: command {name!r} from {ep.value} clashes with a built-in command"
                    )
            self._add_ons = dict(sorted(found.items()))
        return self._add_ons

    def list_commands(self, ctx: click.Context) -> list[str]:
        return [*BUILTIN_COMMANDS, *self.add_ons()]

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in self.commands:
            return self.commands[cmd_name]
        if cmd_name in BUILTIN_COMMANDS:
            module_name, attr = BUILTIN_COMMANDS[cmd_name]
            command = getattr(importlib.import_module(module_name), attr)
        elif cmd_name in self.add_ons():
            ep = self.add_ons()[cmd_name]
            try:
                command = ep.load()
            except Exception as exc:  # a broken add-on must not take the whole CLI down
                print(
                    f"shelfscan: warning: command {cmd_name!r} ({ep.value}) failed to load: {exc}",
                    file=sys.stderr,
                )
                return None
        else:
            return None
        self.add_command(command, cmd_name)
        return command


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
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
