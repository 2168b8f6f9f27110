"""API tokens: stored as SHA-256 digests, never in clear; the clear token is shown once, at creation."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import String
from sqlalchemy.orm import Mapped, mapped_column

from shelfscan.db.base import Base, JsonType, UtcDateTime, utcnow

SCOPES = ("ingest", "read", "admin")


class ApiToken(Base):
    __tablename__ = "api_tokens"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(128))
    #: The first characters of the token, so an operator can tell tokens apart without the secret.
    prefix: Mapped[str] = mapped_column(String(16))
    #: A token carries 256 random bits, so a plain SHA-256 cannot be brute-forced; a slow KDF would
    #: only add latency to every request.
    sha256: Mapped[str] = mapped_column(String(64), unique=True)
    scopes: Mapped[list] = mapped_column(JsonType, default=list)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    revoked_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
