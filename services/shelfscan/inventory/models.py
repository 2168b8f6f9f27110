"""Where every item is now: one row per item, the fusion of its newest estimates.

Rewritten whenever estimates of the item are written (``inventory.positions.refresh_positions``), so
that the fetch-location endpoint is one primary-key lookup and the misplacement report one scan.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import Boolean, Float, ForeignKey, Integer, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from shelfscan.db.base import Base, JsonType, UtcDateTime, utcnow


class ItemPosition(Base):
    __tablename__ = "item_positions"

    item_pk: Mapped[int] = mapped_column(ForeignKey("items.id", ondelete="CASCADE"), primary_key=True)
    x_m: Mapped[float] = mapped_column(Float)
    y_m: Mapped[float] = mapped_column(Float)
    z_m: Mapped[float] = mapped_column(Float)
    sigma_x_m: Mapped[float] = mapped_column(Float)
    sigma_y_m: Mapped[float] = mapped_column(Float)
    sigma_z_m: Mapped[float] = mapped_column(Float)
    qx: Mapped[float | None] = mapped_column(Float)
    qy: Mapped[float | None] = mapped_column(Float)
    qz: Mapped[float | None] = mapped_column(Float)
    qw: Mapped[float | None] = mapped_column(Float)
    yaw_rad: Mapped[float | None] = mapped_column(Float)
    up_axis: Mapped[str | None] = mapped_column(String(2))
    #: The orientation candidates of the estimate the orientation comes from (or, where no fused
    #: estimate has an orientation, of the newest one with candidates): formats.md section 4's
    #: ``orientation_candidates``; null where the plugin gave none.
    orientation_candidates: Mapped[list | None] = mapped_column(JsonType)
    #: Outward normal (map frame, unit) of the box face that looks toward where the robot read it from.
    approach_x: Mapped[float | None] = mapped_column(Float)
    approach_y: Mapped[float | None] = mapped_column(Float)
    approach_z: Mapped[float | None] = mapped_column(Float)
    #: The slot that contains the position, if any.
    slot_pk: Mapped[int | None] = mapped_column(ForeignKey("slots.id", ondelete="SET NULL"), index=True)
    #: The newest estimate fused: its pass, plugin and observation time.
    pass_pk: Mapped[int] = mapped_column(ForeignKey("passes.id", ondelete="CASCADE"), index=True)
    plugin: Mapped[str] = mapped_column(String(64))
    observed_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
    passes_fused: Mapped[int] = mapped_column(Integer, default=1)
    #: Distance from the position to the item's assigned slot (0 inside); null without an assigned slot.
    distance_m: Mapped[float | None] = mapped_column(Float)
    #: ``in_place``, ``misplaced`` or ``uncertain`` from P(assigned slot) (``inventory.slot_fusion``);
    #: null without an assigned slot.
    status: Mapped[str | None] = mapped_column(String(16), index=True)
    #: ``status == "misplaced"``, kept for the readers that filter on it.
    misplaced: Mapped[bool] = mapped_column(Boolean, default=False, index=True)
    #: P(the item stands in its assigned slot | the fused passes).
    p_assigned: Mapped[float | None] = mapped_column(Float)
    #: ``1 - p_assigned``: how sure the service is that the item is not where it was planned.
    confidence: Mapped[float | None] = mapped_column(Float)
    #: The slot of highest posterior probability; null when "in no slot" is the most probable.
    most_probable_slot_pk: Mapped[int | None] = mapped_column(ForeignKey("slots.id", ondelete="SET NULL"))
    #: Posterior per slot id (the assigned slot and every slot above 1e-6); the remainder is
    #: P(in none of them).
    slot_probabilities: Mapped[dict | None] = mapped_column(JsonType)
    #: Why an uncertain item needs a look, in words; null otherwise.
    status_reason: Mapped[str | None] = mapped_column(Text)
    updated_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
