"""Schemas of per-trip pipeline results (``GET /v1/trips/{id}/results``, ``haulwise pipeline show``)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from service.reports.schemas import Figure
from service.schemas import PublicModel


class StateShare(PublicModel):
    """Time, share and distance of one Group A or Group B state (thesis §2.3.1)."""

    seconds: float | None = None
    share: float | None = Field(default=None, description="fraction of the group's base time, 0–1")
    distance_m: float | None = None


class JunctionEvent(PublicModel):
    """A junction or roundabout passed on the trip (thesis §2.3.2; issue 16 for the map fields).

    With a road map (``summary.junction_method`` ``map``) every junction node the matched route passes is an
    event and the map fields are set; without one (``lateral_dynamics``) events are the turns and ring passes
    the lateral dynamics show, and the map fields are null.
    """

    t_s: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    speed_mps: float | None = None
    kind: str | None = Field(
        default=None,
        description="roundabout | mini_roundabout | turn | passed_straight (map) ; roundabout | turn (no map)",
    )
    detector: str | None = None
    peak_lat_accel: float | None = None
    min_radius_m: float | None = None
    t_start_s: float | None = None
    t_end_s: float | None = None
    turn_deg: float | None = Field(default=None, description="accumulated |heading change| over the event [deg]")
    net_turn_deg: float | None = Field(default=None, description="net heading change on the matched path [deg] (map)")
    junction_id: str | None = Field(default=None, description="the map's junction (OSM node or ring) (map)")
    map_kind: str | None = Field(default=None, description="what the map says the junction is (map)")
    entry_arm: str | None = Field(default=None, description="the road the truck came in on (map)")
    exit_arm: str | None = Field(default=None, description="the road the truck left on (map)")
    n_arms: int | None = Field(default=None, description="roads meeting at the junction (map)")
    node_distance_m: float | None = Field(default=None, description="matched route to the junction node [m] (map)")


class TripResultsPublic(PublicModel):
    """A trip's pipeline results; without results (``pending``/``not_computed``) only the status fields."""

    trip_id: int
    trip_code: str
    status: Literal["done", "pending", "not_computed"]
    job_status: str | None = Field(default=None, description="status of the trip's pipeline job, if any")
    message: str | None = Field(default=None, description="why there are no results yet")
    pipeline_version: str | None = None
    computed_at: str | None = None
    summary: dict[str, Any] | None = Field(
        default=None,
        description="distance_m, duration_s, engine_on_s, fuel_used_l, l_per_100km, mass_kg, mass_method, gaps, …",
    )
    steps: dict[str, str] | None = Field(default=None, description="per step: 'ok' or 'skipped: reason'")
    state_a: dict[str, StateShare] | None = None
    state_b: dict[str, StateShare] | None = None
    segment_count: int | None = None
    mass: Figure | None = Field(
        default=None,
        description="departure gross mass the forces used [kg]: measured (weighbridge, FMS gross weight), "
        "estimated (force balance, with its 95 % interval), assumed (nominal)",
    )
    junction_count: Figure | None = Field(
        default=None,
        description="number of junction events: measured where they were matched to a road map, estimated from "
        "the lateral dynamics without one (bends may count, straight-over crossings and mini-roundabouts are missed)",
    )
    junctions: list[JunctionEvent] | None = None
