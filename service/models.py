"""Database models (SQLAlchemy 2), portable across SQLite and PostgreSQL.

Times of samples and trips are epoch seconds as double precision (the logger's own clock domain);
bookkeeping times (created, received) are timezone-aware timestamps.

Raw samples are stored as per-packet columnar blocks: one ``sample_blocks`` row per (packet, trip)
holding each signal's timestamps and values as little-endian float64 byte strings. That keeps every
original timestamp and value bit-exact, makes ingest cost O(1) rows per packet instead of
O(samples), and still lets a query fetch one trip's signals over a time range through the
``(trip_id, t_first)`` index.
"""

from __future__ import annotations

import datetime as dt
from enum import StrEnum
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Double,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
    func,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

#: BIGINT on PostgreSQL, INTEGER (rowid alias, autoincrement) on SQLite
BigId = BigInteger().with_variant(Integer, "sqlite")


class Base(DeclarativeBase):
    type_annotation_map: ClassVar[dict[Any, Any]] = {dict[str, Any]: JSON, list[Any]: JSON}


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


class Role(StrEnum):
    """What a user token may do (devices authenticate with their own keys)."""

    MANAGER = "manager"  # fleet manager: reads its fleet's trips and reports
    ANALYST = "analyst"  # manager's reads plus pipeline runs, fits and simulations
    ADMIN = "admin"  # everything in its fleet (or every fleet when the token has no fleet)


class TripStatus(StrEnum):
    OPEN = "open"
    CLOSED = "closed"


class JobStatus(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"


class Fleet(Base):
    __tablename__ = "fleets"
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    #: IANA time zone of the fleet (trip codes, trip page local times, report labels); None: the setting
    #: ``trip_timezone`` (``HAULWISE_TRIP_TIMEZONE``, default UTC)
    time_zone: Mapped[str | None] = mapped_column(String(64), nullable=True, default=None)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)


class FleetRoadMap(Base):
    """The OSM extract a fleet imported (``geofences import-osm``), kept whole so every worker and API replica
    map-matches that fleet's trips, reads its OSM speed limits and draws its roads from the same file
    (issues 15 and 16); replaced by the next import."""

    __tablename__ = "fleet_road_maps"
    fleet_id: Mapped[int] = mapped_column(ForeignKey("fleets.id", ondelete="CASCADE"), primary_key=True)
    name: Mapped[str] = mapped_column(String(200))  # the file's name (its suffix tells osmium the format)
    sha256: Mapped[str] = mapped_column(String(64))
    n_bytes: Mapped[int] = mapped_column(Integer)
    content: Mapped[bytes] = mapped_column(LargeBinary)
    imported_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)


class Truck(Base):
    __tablename__ = "trucks"
    __table_args__ = (UniqueConstraint("fleet_id", "registration", name="uq_trucks_fleet_registration"),)
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    fleet_id: Mapped[int] = mapped_column(ForeignKey("fleets.id", ondelete="CASCADE"), index=True)
    registration: Mapped[str] = mapped_column(String(64))
    #: vehicle parameters (pipelines.truck.TruckSpec fields; SPEC §7 / Table 3-1 defaults)
    spec: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)


class Driver(Base):
    __tablename__ = "drivers"
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    fleet_id: Mapped[int] = mapped_column(ForeignKey("fleets.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    #: the driver card number seen on the FMS bus (DI message), when known
    card_id: Mapped[str | None] = mapped_column(String(64), nullable=True, index=True)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)


class DriverAssignment(Base):
    """Driver ``driver_id`` drives truck ``truck_id`` from ``valid_from_s`` until the next assignment."""

    __tablename__ = "driver_assignments"
    __table_args__ = (Index("ix_assignments_truck_from", "truck_id", "valid_from_s"),)
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    truck_id: Mapped[int] = mapped_column(ForeignKey("trucks.id", ondelete="CASCADE"))
    driver_id: Mapped[int] = mapped_column(ForeignKey("drivers.id", ondelete="CASCADE"))
    valid_from_s: Mapped[float] = mapped_column(Double)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)


class Device(Base):
    """An in-cab logger bound to one truck; authenticates with ``hwd_<prefix>_<secret>``."""

    __tablename__ = "devices"
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    truck_id: Mapped[int] = mapped_column(ForeignKey("trucks.id", ondelete="CASCADE"), index=True)
    key_prefix: Mapped[str] = mapped_column(String(32), unique=True)
    key_hash: Mapped[str] = mapped_column(String(64))  # sha256 hex of the secret part
    revoked_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)


class ApiToken(Base):
    """A user token ``hwt_<prefix>_<secret>`` with a role, scoped to a fleet (or global for admins)."""

    __tablename__ = "api_tokens"
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    fleet_id: Mapped[int | None] = mapped_column(ForeignKey("fleets.id", ondelete="CASCADE"), nullable=True, index=True)
    role: Mapped[str] = mapped_column(String(16))
    name: Mapped[str] = mapped_column(String(200), default="")
    token_prefix: Mapped[str] = mapped_column(String(32), unique=True)
    token_hash: Mapped[str] = mapped_column(String(64))
    revoked_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)


class Trip(Base):
    """One trip of a truck (thesis §2.1.2): opened by ignition-on or the first packet, closed by
    ignition-off or an idle gap; ``code`` is ``YYYY.MM.DD-t``, counted per truck per day."""

    __tablename__ = "trips"
    __table_args__ = (
        Index("ix_trips_truck_start", "truck_id", "start_s"),
        Index("ix_trips_fleet_start", "fleet_id", "start_s"),
    )
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    fleet_id: Mapped[int] = mapped_column(ForeignKey("fleets.id", ondelete="CASCADE"))
    truck_id: Mapped[int] = mapped_column(ForeignKey("trucks.id", ondelete="CASCADE"))
    driver_id: Mapped[int | None] = mapped_column(
        ForeignKey("drivers.id", ondelete="SET NULL"), nullable=True, index=True
    )
    code: Mapped[str] = mapped_column(String(32))
    day: Mapped[str] = mapped_column(String(10))  # YYYY-MM-DD in the trip time zone
    start_s: Mapped[float] = mapped_column(Double)
    end_s: Mapped[float | None] = mapped_column(Double, nullable=True)
    first_sample_s: Mapped[float] = mapped_column(Double)
    last_sample_s: Mapped[float] = mapped_column(Double)
    ignition_on_s: Mapped[float | None] = mapped_column(Double, nullable=True)
    ignition_off_s: Mapped[float | None] = mapped_column(Double, nullable=True)
    status: Mapped[str] = mapped_column(String(16), default=TripStatus.OPEN)
    weighbridge_mass_kg: Mapped[float | None] = mapped_column(Double, nullable=True)
    n_samples: Mapped[int] = mapped_column(BigInteger, default=0)
    n_packets: Mapped[int] = mapped_column(Integer, default=0)
    archive_uri: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)
    closed_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class Packet(Base):
    """One accepted logger packet, for idempotency (device, seq) and audit."""

    __tablename__ = "packets"
    __table_args__ = (UniqueConstraint("device_id", "seq", name="uq_packets_device_seq"),)
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    device_id: Mapped[int] = mapped_column(ForeignKey("devices.id", ondelete="CASCADE"))
    seq: Mapped[int] = mapped_column(BigInteger)
    content_hash: Mapped[str] = mapped_column(String(64))
    t_first: Mapped[float] = mapped_column(Double)
    t_last: Mapped[float] = mapped_column(Double)
    n_samples: Mapped[int] = mapped_column(Integer)
    n_frames: Mapped[int] = mapped_column(Integer, default=0)
    received_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)


class SampleBlock(Base):
    """The samples one packet carried for one trip: every signal's timestamps and values, bit-exact.

    ``data`` is :func:`service.ingest.blocks.encode_block` output (msgpack map of signal name →
    little-endian float64 timestamps and values). One row per packet (two if an ignition-on inside
    the packet starts a new trip) keeps ingest at a handful of statements per packet; ``signals``
    lists the names inside so a query for a few signals can skip blocks without them.
    """

    __tablename__ = "sample_blocks"
    __table_args__ = (Index("ix_blocks_trip_t", "trip_id", "t_first"),)
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    packet_id: Mapped[int] = mapped_column(ForeignKey("packets.id", ondelete="CASCADE"), index=True)
    trip_id: Mapped[int] = mapped_column(ForeignKey("trips.id", ondelete="CASCADE"))
    t_first: Mapped[float] = mapped_column(Double)
    t_last: Mapped[float] = mapped_column(Double)
    n: Mapped[int] = mapped_column(Integer)
    signals: Mapped[str] = mapped_column(Text)  # comma-separated names in the block
    #: "signals" = decoded by the logger; "can" = decoded here from the packet's raw CAN frames
    source: Mapped[str] = mapped_column(String(8), default="signals", server_default="signals")
    data: Mapped[bytes] = mapped_column(LargeBinary)


class CanBlock(Base):
    """The raw CAN frames one packet carried for one trip, lossless (issue 11), for re-decoding.

    ``data`` is msgpack of the :class:`pipelines.can.Frames` columns (t float64, id uint32, dlc uint8,
    data n × 8 uint8); ``dbc_version`` names the DBC that produced the trip's ``source="can"`` blocks.
    """

    __tablename__ = "can_blocks"
    __table_args__ = (Index("ix_can_blocks_trip_t", "trip_id", "t_first"),)
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    packet_id: Mapped[int] = mapped_column(ForeignKey("packets.id", ondelete="CASCADE"), index=True)
    trip_id: Mapped[int] = mapped_column(ForeignKey("trips.id", ondelete="CASCADE"))
    t_first: Mapped[float] = mapped_column(Double)
    t_last: Mapped[float] = mapped_column(Double)
    n: Mapped[int] = mapped_column(Integer)
    dbc_version: Mapped[str] = mapped_column(String(64))
    counts: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    data: Mapped[bytes] = mapped_column(LargeBinary)


class Job(Base):
    """A unit of background work (pipeline run, map refit, driver fit, what-if simulation).

    Claimed with a lease; a worker heartbeats to extend it, and a job whose lease expired (worker
    died) is claimed again until ``max_attempts``.
    """

    __tablename__ = "jobs"
    __table_args__ = (Index("ix_jobs_status_priority", "status", "priority", "id"),)
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    kind: Mapped[str] = mapped_column(String(32))
    fleet_id: Mapped[int | None] = mapped_column(ForeignKey("fleets.id", ondelete="CASCADE"), nullable=True, index=True)
    payload: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    dedupe_key: Mapped[str | None] = mapped_column(String(200), nullable=True, unique=True)
    status: Mapped[str] = mapped_column(String(16), default=JobStatus.QUEUED)
    priority: Mapped[int] = mapped_column(Integer, default=100)
    #: not claimable before this time [epoch s]: debounces reruns while late packets still arrive
    run_after_s: Mapped[float | None] = mapped_column(Double, nullable=True)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer, default=3)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    worker_id: Mapped[str | None] = mapped_column(String(100), nullable=True)
    lease_until_s: Mapped[float | None] = mapped_column(Double, nullable=True)
    progress: Mapped[float] = mapped_column(Double, default=0.0)
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)
    started_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    finished_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class TripResult(Base):
    """Per-trip pipeline results (issue 4), replaced wholesale when a trip is rerun."""

    __tablename__ = "trip_results"
    trip_id: Mapped[int] = mapped_column(ForeignKey("trips.id", ondelete="CASCADE"), primary_key=True)
    fleet_id: Mapped[int] = mapped_column(ForeignKey("fleets.id", ondelete="CASCADE"), index=True)
    pipeline_version: Mapped[str] = mapped_column(String(32))
    summary: Mapped[dict[str, Any]] = mapped_column(JSON)
    steps: Mapped[dict[str, Any]] = mapped_column(JSON)
    state_a: Mapped[dict[str, Any]] = mapped_column(JSON)
    state_b: Mapped[dict[str, Any]] = mapped_column(JSON)
    n_segments: Mapped[int] = mapped_column(Integer)
    junctions: Mapped[list[Any]] = mapped_column(JSON)
    #: per-trip aggregates reports are computed from (histograms, counts) — see service/reports
    aggregates: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    computed_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now, server_default=func.now())


class SimulatorSession(Base):
    """A driving-simulator session (thesis §3.4) imported for a driver, in the documented CSV format."""

    __tablename__ = "simulator_sessions"
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    fleet_id: Mapped[int] = mapped_column(ForeignKey("fleets.id", ondelete="CASCADE"), index=True)
    driver_id: Mapped[int] = mapped_column(ForeignKey("drivers.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    task: Mapped[str] = mapped_column(String(32))  # drive-cycle | car-following
    assisted: Mapped[bool] = mapped_column(Boolean, default=False)  # feedback force present (AAP sessions)
    n_samples: Mapped[int] = mapped_column(Integer)
    duration_s: Mapped[float] = mapped_column(Double)
    metrics: Mapped[dict[str, Any]] = mapped_column(JSON)  # RMS force, RMS speed error, mean THW (eq 3.45) …
    csv: Mapped[str] = mapped_column(Text)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)


class DriverFit(Base):
    """A fit of a driver's MPC weights (thesis §3.5) to sessions or on-road trips, run as a job."""

    __tablename__ = "driver_fits"
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    fleet_id: Mapped[int] = mapped_column(ForeignKey("fleets.id", ondelete="CASCADE"), index=True)
    driver_id: Mapped[int] = mapped_column(ForeignKey("drivers.id", ondelete="CASCADE"), index=True)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"), nullable=True)
    source: Mapped[str] = mapped_column(String(16))  # sessions | trips
    task: Mapped[str | None] = mapped_column(String(32), nullable=True)
    request: Mapped[dict[str, Any]] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(16), default="queued")  # queued|running|done|failed
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)
    finished_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class Simulation(Base):
    """A what-if request (issue 9): one ``simulation_driver`` job per driver, results per driver."""

    __tablename__ = "simulations"
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    fleet_id: Mapped[int] = mapped_column(ForeignKey("fleets.id", ondelete="CASCADE"), index=True)
    request: Mapped[dict[str, Any]] = mapped_column(JSON)
    job_ids: Mapped[list[Any]] = mapped_column(JSON, default=list)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)


class GeofenceRow(Base):
    """A junction/roundabout geofence of a fleet (thesis §2.3.3): border, core and named gates as GeoJSON.

    ``status`` is ``active`` (crossings are matched) or ``proposed`` (from automatic clustering, waiting
    for a manager to accept or edit it).
    """

    __tablename__ = "geofences"
    __table_args__ = (UniqueConstraint("fleet_id", "key", name="uq_geofences_fleet_key"),)
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    fleet_id: Mapped[int] = mapped_column(ForeignKey("fleets.id", ondelete="CASCADE"), index=True)
    key: Mapped[str] = mapped_column(String(100))  # pipelines Geofence.geofence_id (e.g. osm-<way>)
    name: Mapped[str] = mapped_column(String(200))
    source: Mapped[str] = mapped_column(String(16))  # manual | osm | proposal
    status: Mapped[str] = mapped_column(String(16), default="active")
    lat_deg: Mapped[float] = mapped_column(Double)
    lon_deg: Mapped[float] = mapped_column(Double)
    geojson: Mapped[dict[str, Any]] = mapped_column(JSON)
    info: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)  # e.g. proposal score, detections
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)


class Crossing(Base):
    """One pass of a trip through a geofence, with the pass's 20 Hz traces for route comparisons."""

    __tablename__ = "crossings"
    __table_args__ = (Index("ix_crossings_geofence_route", "geofence_id", "entry_gate", "exit_gate"),)
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    fleet_id: Mapped[int] = mapped_column(ForeignKey("fleets.id", ondelete="CASCADE"), index=True)
    geofence_id: Mapped[int] = mapped_column(ForeignKey("geofences.id", ondelete="CASCADE"))
    trip_id: Mapped[int] = mapped_column(ForeignKey("trips.id", ondelete="CASCADE"), index=True)
    driver_id: Mapped[int | None] = mapped_column(
        ForeignKey("drivers.id", ondelete="SET NULL"), nullable=True, index=True
    )
    truck_id: Mapped[int] = mapped_column(ForeignKey("trucks.id", ondelete="CASCADE"))
    t_enter_s: Mapped[float] = mapped_column(Double)
    t_exit_s: Mapped[float] = mapped_column(Double)
    entry_gate: Mapped[str | None] = mapped_column(String(100), nullable=True)
    exit_gate: Mapped[str | None] = mapped_column(String(100), nullable=True)
    entry_lat_deg: Mapped[float | None] = mapped_column(Double, nullable=True)
    entry_lon_deg: Mapped[float | None] = mapped_column(Double, nullable=True)
    exit_lat_deg: Mapped[float | None] = mapped_column(Double, nullable=True)
    exit_lon_deg: Mapped[float | None] = mapped_column(Double, nullable=True)
    complete: Mapped[bool] = mapped_column(Boolean)
    mass_kg: Mapped[float | None] = mapped_column(Double, nullable=True)
    time_s: Mapped[float | None] = mapped_column(Double, nullable=True)
    length_m: Mapped[float | None] = mapped_column(Double, nullable=True)
    fuel_l: Mapped[float | None] = mapped_column(Double, nullable=True)
    cruise_share: Mapped[float | None] = mapped_column(Double, nullable=True)
    pass_data: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)  # msgpack of the Pass arrays


class TruckMap(Base):
    """A versioned fit of a truck's traction-force and fuel-rate maps (thesis §2.2.6–2.2.8, issue 5)."""

    __tablename__ = "truck_maps"
    __table_args__ = (UniqueConstraint("truck_id", "version", name="uq_truck_maps_version"),)
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    fleet_id: Mapped[int] = mapped_column(ForeignKey("fleets.id", ondelete="CASCADE"), index=True)
    truck_id: Mapped[int] = mapped_column(ForeignKey("trucks.id", ondelete="CASCADE"))
    version: Mapped[int] = mapped_column(Integer)
    window_from_s: Mapped[float | None] = mapped_column(Double, nullable=True)
    window_to_s: Mapped[float | None] = mapped_column(Double, nullable=True)
    trip_ids: Mapped[list[Any]] = mapped_column(JSON, default=list)
    status: Mapped[str] = mapped_column(String(32))  # ok | partial | insufficient_data
    traction: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    fuel: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    power_fuel: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    validation: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    problems: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)  # what was missing, per map
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)


class ReportVersion(Base):
    """A per-fleet counter of the data behind reports (migration 0008, issue 15 item 8): database triggers
    raise it whenever a trip result is written or deleted, or a trip with a result is deleted or changes
    fleet, driver or start, so a cached report is checked with one primary-key read. No foreign key (a
    fleet's deletion cascades to trips whose triggers still write here)."""

    __tablename__ = "report_versions"
    fleet_id: Mapped[int] = mapped_column(BigId, primary_key=True, autoincrement=False)
    version: Mapped[int] = mapped_column(BigInteger)


class ReportRollup(Base):
    """Per-driver-per-day (and per-month) report parts (:mod:`pipelines.fleet.report_rollup`, issue 15 item 8).

    One row per (fleet, span, day, driver, truck, assumed-mass variant): ``span`` ``day`` rows hold one UTC
    day's trips, ``week`` rows (``day`` = the Monday) and ``month`` rows (``day`` = the 1st) the sums of
    their day rows. The aggregates' numbers are float64 bytes in ``agg_f8`` (migration 0008). Maintained in the
    transaction that persists a trip's results, rebuilt by ``haulwise reports rebuild-rollup``;
    ``n_rows``/``id_sum``/``drv_sum`` let a report check the rows against the trips before using them."""

    __tablename__ = "report_rollups"
    __table_args__ = (Index("ix_report_rollups_period", "fleet_id", "span", "assumed", "day"),)
    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    fleet_id: Mapped[int] = mapped_column(ForeignKey("fleets.id", ondelete="CASCADE"))
    span: Mapped[str] = mapped_column(String(8))  # day | week | month
    day: Mapped[str] = mapped_column(String(10))  # ISO date (the 1st for a month row)
    month: Mapped[str] = mapped_column(String(10))  # ISO date of the month's 1st
    driver_id: Mapped[int | None] = mapped_column(ForeignKey("drivers.id", ondelete="CASCADE"), nullable=True)
    truck_id: Mapped[int] = mapped_column(ForeignKey("trucks.id", ondelete="CASCADE"))
    assumed: Mapped[bool] = mapped_column(Boolean)  # include_assumed_mass variant
    n_rows: Mapped[int] = mapped_column(Integer)
    id_sum: Mapped[int] = mapped_column(BigInteger)
    drv_sum: Mapped[int] = mapped_column(BigInteger)
    data: Mapped[dict[str, Any]] = mapped_column(JSON)
    #: the aggregates' numbers as float64 bytes, laid out by ``data["layout"]`` (migration 0008;
    #: ``None``: a row written before it, whose ``data["agg"]`` holds them as JSON)
    agg_f8: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)
    updated_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)
