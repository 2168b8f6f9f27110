"""Per pass and slot: whether the pass covered the slot, and what its reads around it say."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import Boolean, Float, ForeignKey, Integer, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from shelfscan.db.base import Base, JsonType, UtcDateTime, utcnow


class SlotCoverage(Base):
    """One pass's coverage of one slot (docs/service.md, "Coverage").

    ``covered`` is the geometric decision from the antennas' poses at the pass's reads; the rest
    is the evidence beside it: how many poses saw the slot and from how near, the reads of the
    slot's own tags (``reads_per_tag``, EPC -> reads, every tag of the items assigned to it), and
    of the tags around it (neighbour slots' items and reference tags), whose silence makes a
    covered slot ``suspicious``. ``range_m`` and ``beam_half_width_deg`` are the settings it was
    decided with. Rows are replaced when the pass is localized again or its coverage recomputed.
    """

    __tablename__ = "slot_coverage"
    __table_args__ = (UniqueConstraint("pass_pk", "slot_pk"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    pass_pk: Mapped[int] = mapped_column(ForeignKey("passes.id", ondelete="CASCADE"), index=True)
    slot_pk: Mapped[int] = mapped_column(ForeignKey("slots.id", ondelete="CASCADE"), index=True)
    covered: Mapped[bool] = mapped_column(Boolean)
    suspicious: Mapped[bool] = mapped_column(Boolean, default=False)
    #: merged antenna poses that had the slot in range, in the beam and in sight
    poses_in_beam: Mapped[int] = mapped_column(Integer, default=0)
    #: distance and off-boresight angle of the nearest of those poses (null: none)
    nearest_range_m: Mapped[float | None] = mapped_column(Float)
    nearest_off_axis_deg: Mapped[float | None] = mapped_column(Float)
    #: EPC -> reads in this pass, for every tag of the items assigned to the slot (0: unread)
    reads_per_tag: Mapped[dict] = mapped_column(JsonType, default=dict)
    tags_read: Mapped[int] = mapped_column(Integer, default=0)
    neighbour_slots: Mapped[int] = mapped_column(Integer, default=0)
    neighbour_tags: Mapped[int] = mapped_column(Integer, default=0)
    neighbour_tags_read: Mapped[int] = mapped_column(Integer, default=0)
    reference_tags: Mapped[int] = mapped_column(Integer, default=0)
    reference_tags_read: Mapped[int] = mapped_column(Integer, default=0)
    #: why the record deserves a look, in words (null: nothing to say)
    note: Mapped[str | None] = mapped_column(String(256))
    range_m: Mapped[float] = mapped_column(Float)
    beam_half_width_deg: Mapped[float] = mapped_column(Float)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
