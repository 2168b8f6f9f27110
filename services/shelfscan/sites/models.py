"""Site master data: sites, slots (3D boxes), items, their tags, and surveyed reference tags."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import Float, ForeignKey, Integer, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column, relationship

from shelfscan.db.base import Base, UtcDateTime, utcnow
from shelfscan.epcs.gs1 import LOCATION_CHARS


class Site(Base):
    __tablename__ = "sites"

    id: Mapped[int] = mapped_column(primary_key=True)
    site_id: Mapped[str] = mapped_column(String(64), unique=True)
    #: GS1 location (layout.json ``gln``, normalized): EPCIS's readPoint for the site's events.
    gln: Mapped[str | None] = mapped_column(String(LOCATION_CHARS))
    updated_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow, onupdate=utcnow)

    slots: Mapped[list[Slot]] = relationship(back_populates="site")


class Slot(Base):
    """An axis-aligned box in ``map`` where items are planned to stand."""

    __tablename__ = "slots"

    id: Mapped[int] = mapped_column(primary_key=True)
    site_pk: Mapped[int] = mapped_column(ForeignKey("sites.id", ondelete="CASCADE"), index=True)
    slot_id: Mapped[str] = mapped_column(String(64), unique=True)
    #: indexed: the console loads one aisle at a time, and lists the aisles, on every aisle page
    aisle_id: Mapped[str | None] = mapped_column(String(64), index=True)
    min_x_m: Mapped[float] = mapped_column(Float)
    min_y_m: Mapped[float] = mapped_column(Float)
    min_z_m: Mapped[float] = mapped_column(Float)
    max_x_m: Mapped[float] = mapped_column(Float)
    max_y_m: Mapped[float] = mapped_column(Float)
    max_z_m: Mapped[float] = mapped_column(Float)
    #: GS1 location (layout.json ``gln``, normalized): EPCIS's bizLocation of what stands in it.
    gln: Mapped[str | None] = mapped_column(String(LOCATION_CHARS))

    site: Mapped[Site] = relationship(back_populates="slots")


#: a slot's box as six columns, min corner then max corner, for queries that read boxes as arrays
SLOT_BOX_COLUMNS = (Slot.min_x_m, Slot.min_y_m, Slot.min_z_m, Slot.max_x_m, Slot.max_y_m, Slot.max_z_m)


class Item(Base):
    __tablename__ = "items"

    id: Mapped[int] = mapped_column(primary_key=True)
    site_pk: Mapped[int] = mapped_column(ForeignKey("sites.id", ondelete="CASCADE"), index=True)
    item_id: Mapped[str] = mapped_column(String(64), unique=True)
    sku: Mapped[str | None] = mapped_column(String(64))
    slot_pk: Mapped[int | None] = mapped_column(ForeignKey("slots.id", ondelete="SET NULL"), index=True)
    dim_x_m: Mapped[float | None] = mapped_column(Float)
    dim_y_m: Mapped[float | None] = mapped_column(Float)
    dim_z_m: Mapped[float | None] = mapped_column(Float)

    slot: Mapped[Slot | None] = relationship()
    tags: Mapped[list[Tag]] = relationship(back_populates="item", order_by="Tag.id")


class Tag(Base):
    """A tag on an item: its place (``offset``) and dipole ``axis`` in the item frame."""

    __tablename__ = "tags"

    id: Mapped[int] = mapped_column(primary_key=True)
    epc: Mapped[str] = mapped_column(String(64), unique=True)
    item_pk: Mapped[int] = mapped_column(ForeignKey("items.id", ondelete="CASCADE"), index=True)
    offset_x_m: Mapped[float] = mapped_column(Float, default=0.0)
    offset_y_m: Mapped[float] = mapped_column(Float, default=0.0)
    offset_z_m: Mapped[float] = mapped_column(Float, default=0.0)
    axis_x: Mapped[float | None] = mapped_column(Float)
    axis_y: Mapped[float | None] = mapped_column(Float)
    axis_z: Mapped[float | None] = mapped_column(Float)
    array_name: Mapped[str | None] = mapped_column(String(32))
    array_index: Mapped[int | None] = mapped_column(Integer)

    item: Mapped[Item] = relationship(back_populates="tags")


class ReferenceTag(Base):
    """A tag fixed at a surveyed position (a racking upright), for calibrating antennas per pass."""

    __tablename__ = "reference_tags"

    id: Mapped[int] = mapped_column(primary_key=True)
    site_pk: Mapped[int] = mapped_column(ForeignKey("sites.id", ondelete="CASCADE"), index=True)
    epc: Mapped[str] = mapped_column(String(64), unique=True)
    x_m: Mapped[float] = mapped_column(Float)
    y_m: Mapped[float] = mapped_column(Float)
    z_m: Mapped[float] = mapped_column(Float)


class Surface(Base):
    """A reflecting plane of the site (layout.json ``surfaces``): a shelf back, the floor, a wall.

    The plane holds ``point`` and has the unit ``normal`` toward the aisle; ``min``/``max`` bound
    its extent where surveyed (all three NULL where unbounded), ``reflection`` the amplitude
    reflection coefficient where known.
    """

    __tablename__ = "surfaces"
    __table_args__ = (UniqueConstraint("site_pk", "surface_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    site_pk: Mapped[int] = mapped_column(ForeignKey("sites.id", ondelete="CASCADE"), index=True)
    surface_id: Mapped[str] = mapped_column(String(64))
    kind: Mapped[str] = mapped_column(String(16))
    point_x_m: Mapped[float] = mapped_column(Float)
    point_y_m: Mapped[float] = mapped_column(Float)
    point_z_m: Mapped[float] = mapped_column(Float)
    normal_x: Mapped[float] = mapped_column(Float)
    normal_y: Mapped[float] = mapped_column(Float)
    normal_z: Mapped[float] = mapped_column(Float)
    min_x_m: Mapped[float | None] = mapped_column(Float)
    min_y_m: Mapped[float | None] = mapped_column(Float)
    min_z_m: Mapped[float | None] = mapped_column(Float)
    max_x_m: Mapped[float | None] = mapped_column(Float)
    max_y_m: Mapped[float | None] = mapped_column(Float)
    max_z_m: Mapped[float | None] = mapped_column(Float)
    reflection: Mapped[float | None] = mapped_column(Float)
