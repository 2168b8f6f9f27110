"""Settings: one pydantic-settings model, read from ``SHELFSCAN_*`` environment variables.

Nothing here connects to anything; the engine is made by ``shelfscan.db.engine`` when a command
or the app starts.
"""

from __future__ import annotations

from functools import lru_cache

from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_DATABASE_URL = "sqlite:///shelfscan.db"


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="SHELFSCAN_", extra="ignore")

    database_url: str = DEFAULT_DATABASE_URL
    #: Reads per bulk write during ingestion; bounds ingestion memory.
    ingest_chunk_reads: int = 50_000


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    return Settings()
