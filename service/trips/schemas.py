"""Schemas of the trips API: a trip, and a trip's raw samples."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from service.models import TripStatus
from service.schemas import PublicModel


class TripPublic(PublicModel):
    id: int
    code: str = Field(description="YYYY.MM.DD-t, counted per truck per day")
    fleet_id: int
    truck_id: int
    driver_id: int | None
    status: TripStatus
    start_s: float = Field(description="start, epoch s")
    end_s: float | None = Field(description="end, epoch s (null while open)")
    start: str = Field(description="start as ISO 8601 UTC")
    first_sample_s: float
    last_sample_s: float
    ignition_on_s: float | None
    ignition_off_s: float | None
    weighbridge_mass_kg: float | None
    n_samples: int
    n_packets: int


class SignalSamples(PublicModel):
    t: list[float] = Field(description="timestamps, epoch s")
    v: list[float] = Field(description="values in the wire unit")
    unit: str = Field(description="wire unit (thesis Table 2-1, pipelines/signals.py)")


class SamplesPublic(PublicModel):
    trip_id: int
    signals: dict[str, SignalSamples]


class TrackSeries(PublicModel):
    t: list[float] = Field(description="timestamps, epoch s")
    v: list[float] = Field(description="values in the stated unit")


class TrackPoints(PublicModel):
    t: list[float] = Field(description="timestamps, epoch s")
    lat: list[float] = Field(description="WGS84 latitude [deg]")
    lon: list[float] = Field(description="WGS84 longitude [deg]")


class TrackEvent(PublicModel):
    kind: Literal["harsh_accel", "harsh_brake"]
    t_s: float = Field(description="time of the peak, epoch s")
    duration_s: float
    peak_mps2: float = Field(description="peak longitudinal acceleration [m/s²] (negative when braking)")
    lat_deg: float | None = Field(description="position at the peak (GPS interpolated); null without GPS")
    lon_deg: float | None


class RoadLine(PublicModel):
    highway: str = Field(description="OSM highway class")
    lat: list[float]
    lon: list[float]


class MapSettings(PublicModel):
    tile_url: str | None = Field(description="basemap tile URL template ({z}/{x}/{y}); null: no tiles")
    attribution: str | None
    roads: list[RoadLine] = Field(
        default_factory=list,
        description="without tiles: the roads around the track of the fleet's imported OSM extract "
        "(geofences import-osm), else of the deployment's (HAULWISE_OSM_PATH)",
    )


class TripRoadsPublic(PublicModel):
    """The roads around a trip's track from its fleet's OSM extract: what the trip map draws when its basemap
    tiles cannot be loaded."""

    trip_id: int
    road_map: str | None = Field(description="the extract's file name; null: the fleet and the service have none")
    roads: list[RoadLine]


class TrackPublic(PublicModel):
    """A trip downsampled for display: the GPS track, speed and pedal by LTTB, harsh events located on the
    track, who drove which truck and the local start/end times (the dashboard's trip page)."""

    trip_id: int
    code: str
    driver_id: int | None
    driver: str | None = Field(description="driver name")
    truck_id: int
    truck: str = Field(description="truck registration")
    time_zone: str = Field(description="the fleet's time zone (IANA)")
    start_local: str = Field(description="first sample, ISO 8601 in the fleet's time zone")
    end_local: str = Field(description="last sample, ISO 8601 in the fleet's time zone")
    duration_s: float
    max_points: int
    n_raw: dict[str, int] = Field(description="raw sample count per signal before downsampling")
    track: TrackPoints
    speed_source: Literal["wheel_speed", "gps_speed"] | None = Field(
        description="wheel speed where the truck logs it, else GPS speed; null: no speed signal"
    )
    speed_kmh: TrackSeries
    accel_pedal_pct: TrackSeries | None = Field(description="accelerator pedal [%]; null: not measured")
    harsh_events: list[TrackEvent]
    harsh_thresholds: dict[str, float] = Field(description="accel_mps2, brake_mps2, min_duration_s (as the reports)")
    map: MapSettings
