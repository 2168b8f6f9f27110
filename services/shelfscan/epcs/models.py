"""The EPC vocabulary every domain shares: each EPC read or planned has one small integer key.

Sites (planned tags), passes (reads) and the inventory all name tags by this key, so it lives
below them all. Beside the raw hex (authoritative: what the reader saw) each row keeps the GS1
identity its bits encode, where they encode one (:mod:`shelfscan.epcs.gs1`); all NULL otherwise.
"""

from __future__ import annotations

from sqlalchemy import Index, String
from sqlalchemy.orm import Mapped, mapped_column

from shelfscan.db.base import Base
from shelfscan.epcs.gs1 import ELEMENT_STRING_CHARS, EPC_URI_CHARS, SCHEME_CHARS, SERIAL_CHARS


class Epc(Base):
    """Every EPC ever read or planned, interned to a small integer key."""

    __tablename__ = "epcs"
    __table_args__ = (
        Index("ix_epcs_gtin", "gtin"),
        Index("ix_epcs_epc_uri", "epc_uri"),
        Index("ix_epcs_gs1_element_string", "gs1_element_string"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    epc: Mapped[str] = mapped_column(String(64), unique=True)
    #: TDS binary coding scheme, e.g. ``sgtin-96``.
    gs1_scheme: Mapped[str | None] = mapped_column(String(SCHEME_CHARS))
    #: Pure identity URI, e.g. ``urn:epc:id:sgtin:0614141.812345.6789``; several hex EPCs may share
    #: one (the filter value and the coding scheme are not part of the identity).
    epc_uri: Mapped[str | None] = mapped_column(String(EPC_URI_CHARS))
    #: GS1 element string of keyed schemes, e.g. ``(01)80614141123458(21)6789``: what a Digital
    #: Link names.
    gs1_element_string: Mapped[str | None] = mapped_column(String(ELEMENT_STRING_CHARS))
    gtin: Mapped[str | None] = mapped_column(String(14))
    serial: Mapped[str | None] = mapped_column(String(SERIAL_CHARS))
