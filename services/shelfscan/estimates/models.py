"""What localization produced: one row per (pass, plugin, tag) and per (pass, plugin, item), and
per (pass, plugin) how far its sigmas held.

A re-run of the same plugin on the same pass replaces its rows (the unique keys make a duplicate
impossible); each row records the plugin version and the hash of its validated parameters.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import Float, ForeignKey, Integer, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from shelfscan.db.base import Base, JsonType, UtcDateTime, utcnow


class TagEstimate(Base):
    __tablename__ = "tag_estimates"
    __table_args__ = (UniqueConstraint("pass_pk", "plugin", "epc"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    pass_pk: Mapped[int] = mapped_column(ForeignKey("passes.id", ondelete="CASCADE"), index=True)
    job_pk: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"), index=True)
    plugin: Mapped[str] = mapped_column(String(64))
    plugin_version: Mapped[str] = mapped_column(String(32))
    params_hash: Mapped[str] = mapped_column(String(64))
    epc: Mapped[str] = mapped_column(String(64), index=True)
    x_m: Mapped[float] = mapped_column(Float)
    y_m: Mapped[float] = mapped_column(Float)
    z_m: Mapped[float] = mapped_column(Float)
    sigma_x_m: Mapped[float] = mapped_column(Float)
    sigma_y_m: Mapped[float] = mapped_column(Float)
    sigma_z_m: Mapped[float] = mapped_column(Float)
    quality: Mapped[str] = mapped_column(String(8))
    reads_used: Mapped[int] = mapped_column(Integer, default=0)
    observed_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class ItemEstimate(Base):
    __tablename__ = "item_estimates"
    __table_args__ = (UniqueConstraint("pass_pk", "plugin", "item_pk"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    pass_pk: Mapped[int] = mapped_column(ForeignKey("passes.id", ondelete="CASCADE"), index=True)
    job_pk: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"), index=True)
    plugin: Mapped[str] = mapped_column(String(64))
    plugin_version: Mapped[str] = mapped_column(String(32))
    params_hash: Mapped[str] = mapped_column(String(64))
    item_pk: Mapped[int] = mapped_column(ForeignKey("items.id", ondelete="CASCADE"), index=True)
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
    #: The orientations the plugin weighed, most probable first, each as formats.md section 4's
    #: orientation record plus its ``probability`` given this pass; null where the plugin gives no
    #: posterior. With ``qx..qw`` null and candidates present the orientation is ambiguous.
    orientation_candidates: Mapped[list | None] = mapped_column(JsonType)
    quality: Mapped[str] = mapped_column(String(8))
    tags_used: Mapped[int] = mapped_column(Integer, default=0)
    #: P(item stands in slot | this pass) per candidate slot id, under a uniform prior over the
    #: candidates and "in no listed slot", whose probability is ``p_no_slot``. ``plugin`` when the
    #: plugin gave them, ``core`` when the inventory derived them from the position and sigma
    #: (``inventory.slot_probability``); null until then.
    slot_probabilities: Mapped[dict | None] = mapped_column(JsonType)
    p_no_slot: Mapped[float | None] = mapped_column(Float)
    slot_probabilities_source: Mapped[str | None] = mapped_column(String(8))
    #: the height the item was heard best from (``shelfscan.localize.heard_height``); None before 0011
    heard_height_m: Mapped[float | None] = mapped_column(Float)
    #: where the item was heard from and the track's heading there (``shelfscan.localize.heard_position``,
    #: W2; heading None: the antennas did not move); None before 0013
    heard_x_m: Mapped[float | None] = mapped_column(Float)
    heard_y_m: Mapped[float | None] = mapped_column(Float)
    track_heading_rad: Mapped[float | None] = mapped_column(Float)
    observed_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class PassErrorModel(Base):
    """How far one plugin's sigmas held on one pass, for its item estimates or its tag estimates
    (``subject``), fitted against the items' assigned slots (``inventory.error_model``): the sigma
    scale ``s``, the share ``eps`` of lost estimates, their extra spread ``t`` per axis and their
    tails' degrees of freedom (null: Gaussian). No row: not fitted, the plugin's sigma as it is."""

    __tablename__ = "pass_error_models"
    __table_args__ = (UniqueConstraint("pass_pk", "plugin", "subject"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    pass_pk: Mapped[int] = mapped_column(ForeignKey("passes.id", ondelete="CASCADE"), index=True)
    plugin: Mapped[str] = mapped_column(String(64))
    #: "item" or "tag"
    subject: Mapped[str] = mapped_column(String(8))
    sigma_scale: Mapped[float] = mapped_column(Float)
    p_outlier: Mapped[float] = mapped_column(Float)
    outlier_sigma_x_m: Mapped[float] = mapped_column(Float)
    outlier_sigma_y_m: Mapped[float] = mapped_column(Float)
    outlier_sigma_z_m: Mapped[float] = mapped_column(Float)
    outlier_dof: Mapped[float | None] = mapped_column(Float)
    #: the heard height's map (``shelfscan.inventory.height_evidence``, V1); all None: no map
    height_offset_m: Mapped[float | None] = mapped_column(Float)
    height_slope: Mapped[float | None] = mapped_column(Float)
    height_scale_m: Mapped[float | None] = mapped_column(Float)
    height_z_min_m: Mapped[float | None] = mapped_column(Float)
    height_z_max_m: Mapped[float | None] = mapped_column(Float)
    #: the heard position's map along the track (``shelfscan.inventory.along_track_evidence``, A1); all None: no map
    along_offset_m: Mapped[float | None] = mapped_column(Float)
    along_scale_m: Mapped[float | None] = mapped_column(Float)
    along_x_min_m: Mapped[float | None] = mapped_column(Float)
    along_x_max_m: Mapped[float | None] = mapped_column(Float)
    along_y_min_m: Mapped[float | None] = mapped_column(Float)
    along_y_max_m: Mapped[float | None] = mapped_column(Float)
    items_used: Mapped[int] = mapped_column(Integer)
    #: items left out of the fit, heard too far from their slot to stand in it (null: stored before)
    items_heard_elsewhere: Mapped[int | None] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
