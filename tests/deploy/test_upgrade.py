"""Upgrades: forward-only migrations that an old server keeps working through (docs/operations.md)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from _deploy_seed import T0, counts, reads_of, rows_of_blocks, seed, tables
from alembic.script import ScriptDirectory
from shelfscan.db.migrate import alembic_config, current_revision, head_revision, migrations_dir, upgrade
from sqlalchemy import Float, cast, select

FIRST = "0001"


def test_upgrade_from_first_revision_keeps_data(empty_engine):
    upgrade(empty_engine, FIRST)
    assert current_revision(empty_engine) == FIRST
    keys = seed(empty_engine, passes={"P-1": T0})
    before = counts(empty_engine)
    m = tables(empty_engine).tables
    with empty_engine.connect() as c:
        # floats read back as their exact double (PostgreSQL sends a float4 as its shortest decimal otherwise)
        exact = [
            cast(col, Float(53)).label(col.name) if isinstance(col.type, Float) else col
            for col in m["reads"].c
        ]
        reads_before = c.execute(select(*exact).order_by(m["reads"].c.seq)).mappings().all()
        items_before = c.execute(select(m["items"]).order_by(m["items"].c.id)).mappings().all()

    upgrade(empty_engine)

    assert current_revision(empty_engine) == head_revision()
    assert counts(empty_engine) == before
    m = tables(empty_engine).tables
    with empty_engine.connect() as c:
        reads_after = sorted(rows_of_blocks(c, keys["P-1"]), key=lambda r: r["seq"])
        items_after = c.execute(select(m["items"]).order_by(m["items"].c.id)).mappings().all()
    # Every column the first release had still holds what it held (the reads now in blocks, 0010).
    assert reads_after == [dict(r) for r in reads_before]
    assert [{k: r[k] for k in items_before[0]} for r in items_after] == [dict(r) for r in items_before]
    assert reads_of(empty_engine, keys["P-1"]) == len(reads_before)


def test_old_release_can_still_write_at_head(engine):
    """While the new schema is in place the old server keeps inserting rows with only its columns.

    Except reads, since 0010 (its docstring: the one revision that needs the old version stopped):
    the seed writes them as blocks."""
    keys = seed(engine, passes={"P-OLD-SERVER": T0})
    assert reads_of(engine, keys["P-OLD-SERVER"]) > 0


def _revision_files() -> list[Path]:
    script = ScriptDirectory.from_config(alembic_config())
    return [Path(rev.path) for rev in script.walk_revisions() if rev.revision != FIRST]


#: Operations an old server, still running during an upgrade, would break on.
FORBIDDEN_OPS = {"drop_table", "drop_column", "rename_table", "drop_constraint"}


def _unsafe_calls(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    upgrade_fn = next((n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "upgrade"), None)
    if upgrade_fn is None:
        return [f"{path.name}: no upgrade()"]
    problems = []
    for node in ast.walk(upgrade_fn):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)):
            continue
        op, kw = node.func.attr, {k.arg: k.value for k in node.keywords}
        where = f"{path.name} line {node.lineno}"
        if op in FORBIDDEN_OPS:
            problems.append(f"{where}: {op}")
        if op == "alter_column" and "new_column_name" in kw:
            problems.append(f"{where}: alter_column renames a column")
        if op == "alter_column" and _is_false(kw.get("nullable")):
            problems.append(f"{where}: alter_column makes a column NOT NULL")
        if op == "add_column":
            column = next((a for a in node.args if isinstance(a, ast.Call)), None)
            ckw = {k.arg: k.value for k in column.keywords} if column is not None else {}
            if _is_false(ckw.get("nullable")) and "server_default" not in ckw:
                problems.append(f"{where}: add_column NOT NULL without server_default")
    return problems


def _is_false(node: ast.AST | None) -> bool:
    return isinstance(node, ast.Constant) and node.value is False


#: Revisions allowed to break the old version, each with why; docs/operations.md, upgrades, says how
#: to run them (stop the old servers first). Adding one is a decision, so it is listed here by name.
CONTRACTING = {
    "0010_compact_reads.py": "reads move from a row per read into compressed blocks; the row table goes",
}


def _declared_breaking(path: Path) -> str | None:
    """The revision's module-level ``BREAKS_OLD_VERSION`` string, if it declares one."""
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "BREAKS_OLD_VERSION" for t in node.targets
        ):
            return ast.literal_eval(node.value)
    return None


@pytest.mark.parametrize("path", _revision_files(), ids=lambda p: p.name)
def test_later_revisions_only_expand(path):
    if path.name in CONTRACTING:
        assert _declared_breaking(path), f"{path.name} must say why it breaks the old version"
        return
    assert _declared_breaking(path) is None, f"{path.name} breaks the old version but is not in CONTRACTING"
    assert _unsafe_calls(path) == []


def test_the_expand_only_check_catches_a_breaking_revision(tmp_path):
    bad = tmp_path / "0099_bad.py"
    bad.write_text(
        "from alembic import op\nimport sqlalchemy as sa\n"
        "def upgrade():\n"
        "    op.add_column('passes', sa.Column('x', sa.Integer(), nullable=False))\n"
        "    op.drop_column('passes', 'robot_id')\n"
        "    op.alter_column('reads', 'seq', new_column_name='n')\n"
    )
    problems = _unsafe_calls(bad)
    assert len(problems) == 3, problems


def test_migrations_ship_with_the_checkout():
    assert (migrations_dir() / "env.py").is_file()
