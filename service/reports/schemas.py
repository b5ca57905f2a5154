"""Pydantic schemas of the report API (documented in OpenAPI). Units: SI, shares as fractions 0–1."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field


class Subject(BaseModel):
    kind: Literal["driver", "truck", "fleet"]
    id: int
    name: str
    fleet_id: int


class Period(BaseModel):
    from_: str | None = Field(None, alias="from", description="start (ISO 8601 UTC), inclusive; null = open")
    to: str | None = Field(None, description="end (ISO 8601 UTC), exclusive; null = open")
    from_s: float | None = None
    to_s: float | None = None

    model_config = {"populate_by_name": True}


class MassStatistics(BaseModel):
    """Gross mass statistics (thesis Table 2-8) and the PDF over 0.5 t bins (Fig 2-30)."""

    n: int = Field(description="trips with a mass")
    mean_kg: float | None
    median_kg: float | None
    mode_kg: float | None = Field(description="centre of the most populated 0.5 t bin")
    std_kg: float | None
    edges_kg: list[float]
    pdf: list[float] = Field(description="probability density per kg over edges_kg")


class Figures(BaseModel):
    """Every figure of the report (thesis §2.3.4)."""

    n_trips: int
    distance_km: float
    driving_time_s: float = Field(description="time with speed ≥ 0.5 m/s")
    engine_on_s: float
    duration_s: float
    fuel_used_l: float | None
    l_per_100km: float | None
    l_per_100tkm: float | None = Field(description="mass-normalised fuel, L per 100 tonne-km")
    co2_kg: float | None = Field(description="tank-to-wheel CO2, 2.67 kg/L (EN 16258)")
    tonne_km: float
    idle_s: float = Field(description="stationary with the engine on")
    idle_share: float = Field(description="idle time / engine-on time")
    idle_fuel_l: float | None
    state_a_share: dict[str, float] = Field(description="Group A shares of engine-on time (Fig 2-31)")
    state_b_share: dict[str, float] = Field(description="Group B shares of non-stationary time (Fig 2-32)")
    speed_pdf: list[float] = Field(description="PDF of speed given non-zero speed, per m/s (Fig 2-33)")
    accel_pdf: list[float] = Field(description="PDF of acceleration, per m/s² (Fig 2-34)")
    pedal_pdf: list[float] = Field(description="PDF of pedal given non-zero pedal, per % (Fig 2-35)")
    speed_pedal_pdf: list[list[float]] = Field(
        description="bivariate PDF [speed bin][pedal bin] given non-zero pedal (Fig 2-36)"
    )
    cruise_speed_pdf: list[float] = Field(
        description="cruise density vs speed given non-zero speed (Fig 2-37); "
        "the area is the cruise share of moving time"
    )
    cruise_accel_pdf: list[float] = Field(description="cruise density vs acceleration (Fig 2-38)")
    cruise_share_time: float
    cruise_share_by_band: dict[str, float | None] = Field(description="cruise share of distance per speed band")
    high_pedal_high_speed_share: float = Field(description="share of driving time with pedal > 90 % above 20 m/s")
    harsh_accel_per_100km: float | None
    harsh_brake_per_100km: float | None
    band_distance_share: dict[str, float] = Field(description="urban (<50 km/h), rural, motorway (>80 km/h) shares")
    mass: MassStatistics


class Finding(BaseModel):
    """A coaching item: what to change, the estimated saving and the evidence behind it."""

    kind: Literal["cruise_control", "high_pedal", "idling"]
    message: str
    saving_l_per_1000km: float = Field(description="estimated from the fleet's own data over the period")
    evidence: dict[str, Any]


class Roundabouts(BaseModel):
    available: bool
    message: str | None
    rows: list[dict[str, Any]]


class WelchTest(BaseModel):
    t: float | None
    p_value: float | None
    df: float | None
    n_a: int
    n_b: int
    significant_5pct: bool | None = None
    note: str


class Comparison(BaseModel):
    driver_id: int
    name: str
    mass_welch_t_test: WelchTest
    mass: MassStatistics


class WeekFuel(BaseModel):
    week: str = Field(description="Monday of the ISO week (UTC)")
    distance_km: float
    fuel_used_l: float
    n_trips: int
    l_per_100km: float | None


class ReportPublic(BaseModel):
    """A driver, truck or fleet report over a period."""

    subject: Subject
    period: Period
    has_data: bool
    message: str | None = Field(description="why the report is empty, when it is")
    figures: Figures
    adjusted_l_per_100km: float | None = Field(description="mass-and-route-adjusted fuel figure the ranking uses")
    expected_fuel_l: float | None = Field(description="fuel the fleet's average driving would use on this work")
    band_fuel_per_tkm: dict[str, float] = Field(description="fleet fuel per tonne-km per speed band [L/(t·km)]")
    edges: dict[str, list[float]] = Field(description="histogram bin edges (speed m/s, accel m/s², pedal %)")
    findings: list[Finding]
    roundabouts: Roundabouts
    comparison: Comparison | None
    weekly: list[WeekFuel] | None = None


class Comparability(BaseModel):
    comparable: bool
    mass_spread_kg: float | None
    urban_share_spread: float | None
    motorway_share_spread: float | None
    summary: str


class RankedDriver(BaseModel):
    rank: int
    driver_id: int
    name: str
    n_trips: int
    distance_km: float
    fuel_used_l: float | None
    l_per_100km: float | None
    l_per_100tkm: float | None
    adjusted_l_per_100km: float | None
    mean_mass_kg: float | None
    band_distance_share: dict[str, float]
    idle_share: float
    cruise_share_time: float
    high_pedal_high_speed_share: float
    harsh_brake_per_100km: float | None


class RankingPublic(BaseModel):
    """The fleet's drivers ranked on the adjusted fuel figure (lowest first)."""

    fleet_id: int
    period: Period
    has_data: bool
    message: str | None
    fleet_l_per_100km: float | None
    band_fuel_per_tkm: dict[str, float]
    comparability: Comparability
    drivers: list[RankedDriver]
    weekly: list[WeekFuel]


class NamedRef(BaseModel):
    id: int
    name: str


class MePublic(BaseModel):
    """Who the token belongs to, and the fleet's drivers and trucks (for the dashboard)."""

    role: str
    fleet_id: int | None
    drivers: list[NamedRef]
    trucks: list[NamedRef]
