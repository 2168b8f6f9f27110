"""Alembic, driven from code: the revisions live in the top-level ``migrations/`` folder.

Every command checks its database against head before it runs (``open_engine``), so that check
does not import alembic: the head is read from the revision files and the current revision from
the ``alembic_version`` table. Alembic itself (about 0.7 s to import and to load the revision
scripts) is imported only to migrate, or where the history is not a plain chain of revisions.
"""

from __future__ import annotations

import ast
import os
from pathlib import Path
from typing import TYPE_CHECKING

from sqlalchemy import Engine, inspect, text

if TYPE_CHECKING:
    from alembic.config import Config

#: the table alembic records the current revision in (its default; env.py does not change it)
VERSION_TABLE = "alembic_version"


def migrations_dir() -> Path:
    """``migrations/`` of this checkout, or ``SHELFSCAN_MIGRATIONS_DIR`` where the code was installed
    elsewhere (the container image sets it)."""
    configured = os.environ.get("SHELFSCAN_MIGRATIONS_DIR")
    return Path(configured) if configured else Path(__file__).resolve().parents[3] / "migrations"


def alembic_config(engine: Engine | None = None) -> Config:
    from alembic.config import Config

    config = Config()
    config.set_main_option("script_location", str(migrations_dir()))
    if engine is not None:
        config.set_main_option(
            "sqlalchemy.url", engine.url.render_as_string(hide_password=False).replace("%", "%%")
        )
        config.attributes["engine"] = engine
    return config


def head_revision() -> str | None:
    """The revision ``upgrade`` goes to: alembic's head, from the revision files' declarations
    when they form one chain (:func:`declared_head`), else from alembic itself."""
    head = declared_head(migrations_dir() / "versions")
    if head is not None:
        return head
    from alembic.script import ScriptDirectory

    return ScriptDirectory.from_config(alembic_config()).get_current_head()


def declared_head(versions: Path) -> str | None:
    """The one revision no other revision file names as its ``down_revision``, read from the
    files' literal ``revision = ...`` and ``down_revision = ...`` without running them; None when
    that is not clear-cut (no files, a file whose values are not literals, a revision declared
    twice, several heads), which leaves the answer to alembic."""
    revisions: set[str] = set()
    downs: set[str] = set()
    for path in sorted(versions.glob("*.py")):
        declared = _declarations(path)
        if declared is None:
            return None
        revision, down = declared
        if revision in revisions:
            return None
        revisions.add(revision)
        downs.update(down)
    heads = revisions - downs
    if len(heads) != 1 or not downs <= revisions:
        return None
    return heads.pop()


def _declarations(path: Path) -> tuple[str, tuple[str, ...]] | None:
    values: dict[str, object] = {}
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and node.value is not None:
            name, value = node.target.id, node.value
        elif (
            isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)
        ):
            name, value = node.targets[0].id, node.value
        else:
            continue
        if name in ("revision", "down_revision"):
            try:
                values[name] = ast.literal_eval(value)
            except ValueError:
                return None
    revision, down = values.get("revision"), values.get("down_revision", ...)
    if not isinstance(revision, str) or down is ...:
        return None
    if down is None:
        return revision, ()
    if isinstance(down, str):
        return revision, (down,)
    if isinstance(down, tuple | list) and all(isinstance(d, str) for d in down):
        return revision, tuple(down)
    return None


def current_revision(engine: Engine) -> str | None:
    """The revision the database is at (None for an empty one), as alembic records it."""
    with engine.connect() as connection:
        if not inspect(connection).has_table(VERSION_TABLE):
            return None
        rows = connection.execute(text(f"SELECT version_num FROM {VERSION_TABLE}")).scalars().all()
        if len(rows) <= 1:
            return rows[0] if rows else None
        # several heads recorded: alembic's own error says so
        from alembic.runtime.migration import MigrationContext

        return MigrationContext.configure(connection).get_current_revision()


def upgrade(engine: Engine, revision: str = "head") -> None:
    from alembic import command

    command.upgrade(alembic_config(engine), revision)
