"""Writes a benchmark's table into its marked block of a docs page, leaving the rest alone.

A block is delimited by ``<!-- BEGIN name -->`` and ``<!-- END name -->``; a missing block is
appended at the end of the page.
"""

from __future__ import annotations

from pathlib import Path

DOCS = Path(__file__).resolve().parents[2] / "docs"


def replace_block(page: str | Path, name: str, body: str) -> Path:
    path = Path(page) if Path(page).is_absolute() else DOCS / page
    begin, end = f"<!-- BEGIN {name} -->", f"<!-- END {name} -->"
    block = f"{begin}\n{body.rstrip()}\n{end}"
    text = path.read_text() if path.exists() else ""
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        _, tail = rest.split(end, 1)
        text = head + block + tail
    else:
        text = text.rstrip() + ("\n\n" if text else "") + block + "\n"
    path.write_text(text)
    return path
