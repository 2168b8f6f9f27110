"""Settings: one pydantic-settings model, read from ``SHELFSCAN_*`` environment variables.

Nothing here connects to anything; the engine is made by ``shelfscan.db.engine`` when a command
or the app starts.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_DATABASE_URL = "sqlite:///shelfscan.db"


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="SHELFSCAN_", extra="ignore")

    database_url: str = DEFAULT_DATABASE_URL
    #: Reads per bulk write during ingestion; bounds ingestion memory.
    ingest_chunk_reads: int = 50_000
    #: Parse passes in a child process while this one stores them: ``auto`` does so for files of
    #: at least ``ingest_parse_process_min_bytes`` when a second core is free.
    ingest_parse_process: Literal["auto", "always", "never"] = "auto"
    ingest_parse_process_min_bytes: int = 16 * 1024**2
    #: A CSV line longer than this is refused (a pass CSV line is about 150 characters).
    ingest_max_line_chars: int = 64 * 1024
    #: A compressed pass that inflates to more than this is refused (a decompression bomb).
    ingest_max_inflated_bytes: int = 16 * 1024**3
    #: One MCAP record (a chunk) larger than this, compressed or inflated, is refused.
    ingest_max_record_bytes: int = 256 * 1024**2

    # --- HTTP API, jobs, inventory and reports ---
    #: Largest pass upload the API accepts, in bytes (the body is streamed to disk, never held in memory).
    upload_max_bytes: int = 2 * 1024**3
    #: Largest JSON request body (a layout, a batch of ids), checked before it is read or parsed.
    json_max_bytes: int = 64 * 1024**2
    #: A request body that sends nothing for this long is dropped (408), freeing its connection.
    body_idle_timeout_s: float = 30.0
    #: Pass uploads received at once; more get 503 with Retry-After.
    upload_max_concurrent: int = 4
    #: Folder uploads are spooled to while they are ingested; the system temp folder when unset.
    upload_dir: str | None = None
    #: Plugins queued for every newly ingested pass; empty disables automatic localization.
    auto_localize_plugins: list[str] = ["auto"]
    #: The plugins ``--plugin auto`` runs, in this order (a JSON list of names, e.g.
    #: ``'["3dloc", "mrl"]'``); empty: every installed plugin that declares ``auto_order``, in
    #: ascending ``auto_order``.
    auto_order: list[str] = []
    #: Run a job worker inside ``shelfscan serve``: None means "only on SQLite" (the embedded default).
    serve_worker: bool | None = None
    #: A worker's lease on a job; it renews the lease every third of this while the job runs.
    job_lease_s: float = 60.0
    #: Seconds an idle worker waits before looking for work again.
    job_poll_s: float = 1.0
    #: Attempts before a job is moved to ``failed``; the wait before retry n is backoff * 2**(n-1).
    job_max_attempts: int = 3
    job_backoff_s: float = 5.0
    #: A localization splits a pass into shards, one child job each, that any worker may take:
    #: one per aisle of the layout, and tags outside any aisle in shards of at most this many
    #: tags (an item's tags never split). 0 localizes the pass as one job.
    localize_shard_tags: int = Field(2000, ge=0)
    #: Extra job kinds: import paths of modules that define ``JOB_KINDS = {kind: handler}``.
    job_kind_modules: list[str] = []
    #: Estimates of an item older than this before its newest one are not fused into its position.
    fusion_window_h: float = 72.0
    #: Older estimates further than this many combined sigmas from the newest mean the item moved.
    fusion_consistency_k: float = 3.0
    #: The share of one pass's error that the item's other passes repeat (rho, 0-1): the same
    #: shelves reflect the same way every night. 1 counts passes that agree as one pass's
    #: evidence and never lets their fused sigma shrink below the sharpest; 0 takes them as
    #: independent (docs/service.md, "Across passes").
    fusion_error_correlation: float = Field(1.0, ge=0.0, le=1.0)
    #: Prior probability that an item does not stand in its assigned slot (epsilon); the slot
    #: decision multiplies it with the passes' evidence (docs/service.md, "Misplaced, uncertain").
    #: The default equals 1 - in_place_above_p, so that no item is "in place" on the prior alone.
    misplaced_prior: float = Field(0.05, gt=0.0, lt=1.0)
    #: An item is misplaced when P(assigned slot) falls below this, in place when it rises above
    #: ``in_place_above_p``, and uncertain ("needs a look") in between.
    misplaced_below_p: float = Field(0.05, gt=0.0, lt=1.0)
    in_place_above_p: float = Field(0.95, gt=0.0, lt=1.0)
    #: A night's passes for ``shelfscan nightly --date D`` are those started in the 24 h before
    #: D at this hour (UTC); schedule the nightly cron after it (e.g. "30 6 * * *").
    night_ends_hour_utc: int = 6
    #: When the workers run the nightly job themselves (a cron expression, UTC); unset disables.
    nightly_cron: str | None = None
    #: Folder the nightly job writes ``misplaced-<date>.{json,csv,html}``,
    #: ``uncertain-<date>.{json,csv,html}``, ``epcis-<date>.jsonld`` and ``coverage-<date>.json``
    #: into; unset skips writing.
    report_dir: str | None = None
    #: URL the nightly job POSTs its report to as JSON; unset skips posting.
    report_webhook_url: str | None = None
    report_webhook_timeout_s: float = 10.0
    #: Seconds a verified API token is trusted without looking it up again (revocation delay).
    token_cache_s: float = 10.0
    #: Log level and format of the service's logs (JSON lines on stderr).
    log_level: str = "INFO"
    #: Log one line per HTTP request.
    access_log: bool = True

    # --- coverage (docs/service.md, "Coverage") ---
    #: A slot is covered by an antenna pose within this distance of its centre (m): the forward
    #: link's range with a 10 dB fade margin (a Rayleigh fade is deeper only 10 % of the time) for
    #: a 30 dBm reader, 1 dB cable, 8.5 dBic antenna and a -18 dBm tag behind 6 dB of cardboard.
    coverage_range_m: float = Field(2.2, gt=0.0)
    #: ... and within this angle of the antenna's boresight (degrees): half the 70-degree
    #: half-power beamwidth of the 8.5 dBic circularly polarised panel the reader model assumes.
    coverage_beam_half_width_deg: float = Field(35.0, gt=0.0, le=180.0)
    #: Slots and reference tags within this distance of a slot's box are its neighbours, whose reads
    #: cross-check its coverage (m): inside the beam's footprint, +-0.63 m at 0.9 m and 35 degrees.
    coverage_neighbourhood_m: float = Field(0.5, ge=0.0)
    #: An item whose slot was covered but whose tags were not read is "unread" until it stayed
    #: unread in this many covered passes in a row, then "missing" (one pass may be an RF null).
    missing_after_passes: int = Field(2, ge=1)

    # --- retention ---
    #: Raw reads of passes older than this age (``30d``, ``12h``, ``2w``) are dropped by the nightly
    #: job, as ``shelfscan prune --older-than`` does; unset keeps raw reads forever.
    reads_retention: str | None = None

    @model_validator(mode="after")
    def _thresholds_in_order(self) -> Settings:
        if not self.misplaced_below_p < self.in_place_above_p:
            raise ValueError(
                f"SHELFSCAN_MISPLACED_BELOW_P ({self.misplaced_below_p}) must be smaller than "
                f"SHELFSCAN_IN_PLACE_ABOVE_P ({self.in_place_above_p})"
            )
        return self


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    return Settings()
