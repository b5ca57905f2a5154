"""Schemas of geofences, crossings, per-route comparisons and the Table 2-7 summary (issue 6)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from service.schemas import PublicModel

GeofenceStatus = Literal["active", "proposed"]


class GeofencePublic(PublicModel):
    id: int
    key: str = Field(description="the geofence's id in its GeoJSON (unique per fleet)")
    name: str
    source: Literal["manual", "osm", "proposal"]
    status: GeofenceStatus
    lat_deg: float = Field(description="centre latitude, WGS84")
    lon_deg: float = Field(description="centre longitude, WGS84")
    entries: list[str] = Field(description="entry gate names")
    exits: list[str] = Field(description="exit gate names")
    info: dict[str, Any] = Field(description="source details (OSM way ids; a proposal's cluster statistics)")
    n_crossings: int | None
    geojson: dict[str, Any] = Field(description="the geofence as a GeoJSON FeatureCollection")


class CrossingPublic(PublicModel):
    id: int
    trip_id: int
    driver_id: int | None
    truck_id: int
    t_enter_s: float
    t_exit_s: float
    entry_gate: str | None
    exit_gate: str | None
    entry_lat_deg: float | None
    entry_lon_deg: float | None
    exit_lat_deg: float | None
    exit_lon_deg: float | None
    complete: bool = Field(description="entered through an entry gate and left through an exit gate")
    mass_kg: float | None
    time_s: float | None
    fuel_l: float | None
    cruise_share: float | None


class CrossingLog(PublicModel):
    geofence_id: int
    name: str
    n: int
    crossings: list[CrossingPublic]
    reason: str | None = Field(description="why the log is empty")


class TypicalPass(PublicModel):
    """The driver's most typical pass along the route (thesis §2.3.3), per sample."""

    distance_m: list[float | None]
    speed_mps: list[float | None]
    fuel_l: list[float | None]
    state_a: list[str]
    state_b: list[str]
    gear: list[int | None]
    traction_force_n: list[float | None]


class DriverRoute(PublicModel):
    driver: str
    n_passes: int
    typical_trip_id: str
    typical_score: float | None
    fuel_typical_l: float | None
    time_typical_s: float | None
    cruise_pct_typical: float | None
    fuel_mean_l: float | None
    fuel_ci_l: list[float | None] = Field(description="95 % interval of the mean fuel [L]")
    time_mean_s: float | None
    cruise_pct_mean: float | None
    cruise_pct_ci: list[float | None]
    typical_pass: TypicalPass


class RouteComparison(PublicModel):
    """Per-route comparison of drivers (most typical pass per driver, Figs 2-25…2-29)."""

    geofence: str = Field(description="geofence key")
    entry: str
    exit: str
    reference_driver: str | None = None
    drivers: list[DriverRoute]
    fuel_diff_pct: dict[str, float | None] = Field(default_factory=dict)
    time_diff_pct: dict[str, float | None] = Field(default_factory=dict)
    fuel_mean_diff_pct: dict[str, float | None] = Field(default_factory=dict)
    fuel_mean_diff_ci_pct: dict[str, list[float | None]] = Field(default_factory=dict)
    reason: str | None = Field(default=None, description="why there is no comparison")


class SummaryRow(PublicModel):
    """One driver on one geofence's most frequent route (Table 2-7, long format)."""

    geofence_id: int
    name: str
    lat_deg: float
    lon_deg: float
    entry_gate: str
    exit_gate: str
    route_passes: int
    driver: str
    n_passes: int
    cruise_pct_mean: float | None
    cruise_pct_ci_low: float | None
    cruise_pct_ci_high: float | None
    fuel_typical_l: float | None
    fuel_mean_l: float | None
    fuel_ci_low_l: float | None
    fuel_ci_high_l: float | None
    time_typical_s: float | None
    fuel_diff_typical_pct: float | None
    fuel_diff_mean_pct: float | None
    reference_driver: str | None


class SummaryPublic(PublicModel):
    rows: list[SummaryRow]
    reason: str | None


class ImportReport(PublicModel):
    found: int
    added: int
    skipped_existing: int
    trips_requeued: int = Field(default=0, description="processed trips queued to be matched (those passing near)")
    warning: str | None = Field(default=None, description="e.g. no trip of the fleet passes near these roundabouts")
    road_map: str | None = Field(
        default=None,
        description="the extract kept as the fleet's road map (map-matched junctions, OSM speed limits, the "
        "no-tiles roads of its trip pages, for trips processed from now on); None when too large to keep",
    )


class ProposeReport(PublicModel):
    clusters: int | None = Field(default=None, description="DBSCAN clusters of junction detections")
    proposed: int = Field(description="new proposed geofences (clusters not covered by an existing geofence)")
    reason: str | None = None
