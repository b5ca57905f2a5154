"""Service configuration: one validated ``Settings`` object from ``HAULWISE_*`` environment variables
or a ``.env`` file. Safe defaults make ``haulwise serve`` work with no configuration (SQLite under
the repository's ``var/``, see :func:`default_var_dir`)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


def default_var_dir() -> Path:
    """Where ``make run`` keeps the embedded database and archives: ``<repository>/var`` when the package runs
    from its repository (an editable install, as ``make venv`` makes), else ``./var``. So ``haulwise`` run
    from another folder finds the demo's database instead of creating an empty one there (issue 18)."""
    root = Path(__file__).resolve().parents[1]
    if (root / "Makefile").is_file() and (root / "migrations").is_dir():
        return root / "var"
    return Path("var").resolve()


class Settings(BaseSettings):
    """All tunables of the API, the worker and the CLI."""

    model_config = SettingsConfigDict(env_prefix="HAULWISE_", env_file=".env", extra="ignore")

    database_url: str = Field(
        default_factory=lambda: f"sqlite:///{default_var_dir() / 'haulwise.db'}",
        description="SQLAlchemy URL: sqlite:///path (embedded default, WAL) or postgresql+psycopg://…",
    )
    archive_dir: str = Field(
        default_factory=lambda: str(default_var_dir() / "archive"),
        description="folder or fsspec URL for MCAP trip archives (default: the database's var/archive)",
    )
    dem_path: str | None = Field(
        default=None,
        description="GeoTIFF ground-elevation model for the road "
        "gradient (thesis §2.2.3); GPS altitude is the labelled fallback without it",
    )
    osm_path: str | None = Field(
        default=None,
        description="OSM extract (.osm.pbf) of the fleet's region: junctions are found by map matching "
        "(without it, from the lateral dynamics)",
    )
    report_speed_limit_kmh: float = Field(
        default=90.0,
        gt=0,
        description="speed limit of the driver score's overspeed sub-score [km/h] (EU trucks: 90 km/h limiter)",
    )
    log_level: str = Field(default="INFO", description="logging level")
    log_json: bool = Field(default=True, description="structured JSON log lines")

    # ingest limits
    max_body_bytes: int = Field(default=8 * 1024 * 1024, gt=0, description="largest request body on the wire")
    max_decompressed_bytes: int = Field(default=32 * 1024 * 1024, gt=0, description="largest body after gunzip")
    max_samples_per_packet: int = Field(default=200_000, gt=0)
    future_tolerance_s: float = Field(
        default=300.0, ge=0, description="how far ahead of the server clock a timestamp may lie"
    )
    earliest_timestamp_s: float = Field(
        default=946684800.0, description="timestamps before this are rejected (2000-01-01)"
    )
    pipeline_settle_s: float = Field(
        default=30.0, ge=0, description="a closed trip's pipeline runs once no packet for it arrived for this long"
    )
    trip_idle_gap_s: float = Field(default=1800.0, gt=0, description="a trip closes after this long without data")
    rate_limit_packets_per_s: float = Field(default=20.0, gt=0, description="per-device sustained packet rate")
    rate_limit_burst: int = Field(default=200, gt=0, description="per-device burst")
    rate_limit_samples_per_s: float = Field(
        default=1_000_000.0,
        gt=0,
        description="per-device sustained samples/s (a driving truck sends ≈ 537; a backfill is allowed to be fast, "
        "but one device cannot take the whole service)",
    )
    rate_limit_samples_burst: float = Field(
        default=20_000_000.0, gt=0, description="per-device samples banked (≈ 10 h of driving; ≥ the largest packet)"
    )
    rate_limit_bytes_per_s: float = Field(default=32 * 1024 * 1024, gt=0, description="per-device request bytes/s")
    rate_limit_bytes_burst: float = Field(
        default=256 * 1024 * 1024, gt=0, description="per-device request bytes banked (≥ the largest body)"
    )
    max_inflight_requests: int = Field(
        default=64, gt=0, description="ingest requests decoding or storing per process before shedding with 503"
    )
    max_heavy_decodes: int = Field(
        default=4, gt=0, description="gzip or > 256 KiB bodies decoded at once per process (each within its budget)"
    )
    body_timeout_s: float = Field(
        default=30.0, gt=0, description="an ingest body must arrive completely within this long (else 408)"
    )
    header_timeout_s: float = Field(
        default=10.0, gt=0, description="a request's headers must arrive completely within this long"
    )
    max_header_bytes: int = Field(default=16 * 1024, gt=0, description="request line + headers, at most (else 431)")
    keepalive_timeout_s: float = Field(default=5.0, gt=0, description="an idle keep-alive connection is closed after")
    max_connections: int = Field(
        default=1000, gt=0, description="open connections per API process; beyond it the longest-idle one is closed"
    )
    db_pool_size: int = Field(default=8, gt=0)
    sqlite_synchronous: str = Field(default="FULL", description="SQLite synchronous pragma (FULL = durable)")
    raw_retention_days: float = Field(
        default=90.0,
        gt=0,
        description="raw sample blocks of closed, archived "
        "trips older than this are purged by `haulwise lifecycle purge`",
    )
    trip_timezone: str = Field(
        default="UTC",
        description="the time zone of a fleet without its own (fleets.time_zone): trip codes YYYY.MM.DD-t, local "
        "times on the trip page, report days and dates given without an offset",
    )
    map_tile_url: str = Field(
        default="https://tile.openstreetmap.org/{z}/{x}/{y}.png",
        description="basemap tile URL template of the dashboard's trip map ({z}/{x}/{y}); empty = no tiles "
        "(the track, events and the fleet's imported roundabouts/geofences still draw)",
    )
    map_tile_attribution: str = Field(
        default="© OpenStreetMap contributors", description="attribution shown on the trip map with the tiles"
    )

    @field_validator("sqlite_synchronous")
    @classmethod
    def _check_sync(cls, v: str) -> str:
        if v.upper() not in {"OFF", "NORMAL", "FULL", "EXTRA"}:
            raise ValueError(f"sqlite_synchronous must be OFF|NORMAL|FULL|EXTRA, got {v!r}")
        return v.upper()

    @field_validator("database_url")
    @classmethod
    def _check_url(cls, v: str) -> str:
        if not (v.startswith("sqlite") or v.startswith("postgresql")):
            raise ValueError(f"database_url must be a sqlite:// or postgresql:// URL, got {v!r}")
        if v.startswith("postgresql://"):
            v = "postgresql+psycopg://" + v[len("postgresql://") :]
        return v


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process-wide settings (read once)."""
    return Settings()
