"""Interning EPCs: every EPC read or planned gets one small integer key in ``epcs``.

Safe under concurrent writers: rows are inserted with "on conflict do nothing" and then looked up,
so two ingests that meet the same new EPC both end up with the one key. A new EPC's GS1 identity
is decoded as it is inserted, so each distinct EPC is decoded once, ever, not once per read.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from sqlalchemy import Connection, or_, select
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.orm import Session

from shelfscan.epcs.gs1 import decode_epc
from shelfscan.epcs.models import Epc

#: EPCs per statement: below SQLite's bound-parameter limit, large enough to be few round trips.
_BATCH = 5_000


def epc_row(epc: str) -> dict[str, Any]:
    """The ``epcs`` row of an (upper-cased) EPC: its hex and the GS1 fields its bits encode."""
    identity = decode_epc(epc)
    if identity is None:
        return {
            "epc": epc,
            "gs1_scheme": None,
            "epc_uri": None,
            "gs1_element_string": None,
            "gtin": None,
            "serial": None,
        }
    return {
        "epc": epc,
        "gs1_scheme": identity.scheme,
        "epc_uri": identity.epc_uri,
        "gs1_element_string": identity.element_string,
        "gtin": identity.gtin,
        "serial": identity.serial,
    }


def intern_epcs(connection: Connection, epcs: Iterable[str]) -> dict[str, int]:
    """``{epc: epc_pk}`` for every (already upper-cased) EPC, inserting the new ones."""
    wanted = list(dict.fromkeys(epcs))
    keys: dict[str, int] = {}
    insert = pg_insert if connection.dialect.name == "postgresql" else sqlite_insert
    for start in range(0, len(wanted), _BATCH):
        batch = wanted[start : start + _BATCH]
        found = dict(connection.execute(select(Epc.epc, Epc.id).where(Epc.epc.in_(batch))).all())
        new = [epc for epc in batch if epc not in found]
        if new:
            connection.execute(
                insert(Epc).on_conflict_do_nothing(index_elements=["epc"]), [epc_row(e) for e in new]
            )
            found.update(connection.execute(select(Epc.epc, Epc.id).where(Epc.epc.in_(new))).all())
        keys.update(found)
    return keys


def epcs_of_identities(
    session: Session | Connection, *, epc_uris: Iterable[str] = (), element_strings: Iterable[str] = ()
) -> dict[str, list[str]]:
    """The hex EPCs known for each pure identity URI and each GS1 element string asked, in key
    order (one identity may have several encodings); identities no stored EPC has are left out."""
    uris, elements = set(epc_uris), set(element_strings)
    if not uris and not elements:
        return {}
    query = (
        select(Epc.epc, Epc.epc_uri, Epc.gs1_element_string)
        .where(or_(Epc.epc_uri.in_(uris), Epc.gs1_element_string.in_(elements)))
        .order_by(Epc.id)
    )
    out: dict[str, list[str]] = {}
    for epc, uri, element in session.execute(query):
        if uri in uris:
            out.setdefault(uri, []).append(epc)
        if element in elements:
            out.setdefault(element, []).append(epc)
    return out
