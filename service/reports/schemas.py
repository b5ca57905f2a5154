"""Pydantic schemas of the report API (documented in OpenAPI). Units: SI, shares as fractions 0–1.

Every report and ranking figure is a :class:`Figure`: its value, unit and whether it is measured, missing
(null, never 0), assumed or estimated."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field, model_validator

FigureStatus = Literal["measured", "missing", "assumed", "estimated"]


class Figure(BaseModel):
    """One report figure with its provenance — the one type for every figure of reports and rankings.

    * ``measured``: from logged signals (over the trips that logged them; ``reason`` then says how many
      trips lacked the signal, if any)
    * ``missing``: ``value`` is null — the inputs were not logged (e.g. a GPS-only phone trip has no fuel,
      cruise, pedal or brake signal); shown as "not measured", never as 0
    * ``assumed``: computed from an assumed input (the nominal 40 t mass, a default truck spec)
    * ``estimated``: from a heuristic (e.g. idle vs PTO work split by fuel rate without a PTO signal)
    """

    value: float | None = Field(description="null when not measured")
    status: FigureStatus
    reason: str | None = Field(None, description="why missing / how assumed or estimated / partial coverage")
    unit: str = Field(description="unit of value (SI; shares as fractions 0-1)")

    @model_validator(mode="after")
    def _missing_is_null(self) -> Figure:
        if (self.value is None) != (self.status == "missing"):
            raise ValueError("a figure is null exactly when its status is 'missing'")
        return self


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
    time_zone: str | None = Field(None, description="the fleet's time zone (IANA) of the local labels")
    from_local: str | None = Field(None, description="start in the fleet's time zone (ISO 8601 with offset)")
    to_local: str | None = Field(None, description="end in the fleet's time zone")

    model_config = {"populate_by_name": True}


class MassStatistics(BaseModel):
    """Gross mass statistics (thesis Table 2-8) and the PDF over 0.5 t bins (Fig 2-30).

    Nominal (assumed) masses are left out unless the request includes them (``status: assumed``)."""

    status: FigureStatus = "measured"
    reason: str | None = None
    n_assumed: int = Field(0, description="trips whose assumed nominal mass is included")
    n: int = Field(description="trips with a mass")
    mean_kg: float | None
    median_kg: float | None
    mode_kg: float | None = Field(description="centre of the most populated 0.5 t bin")
    std_kg: float | None
    edges_kg: list[float]
    pdf: list[float] = Field(description="probability density per kg over edges_kg")


class Figures(BaseModel):
    """Every figure of the report; each scalar is a :class:`Figure` (value, status, reason, unit)."""

    n_trips: int
    distance_km: Figure
    driving_time_s: Figure = Field(description="time with speed ≥ 0.5 m/s (1.8 km/h)")
    engine_on_s: Figure
    duration_s: Figure
    fuel_used_l: Figure
    l_per_100km: Figure = Field(description="over the distance of the trips with a fuel signal")
    l_per_100tkm: Figure = Field(description="mass-normalised fuel, L per 100 tonne-km (measured masses only)")
    co2_kg: Figure = Field(description="tank-to-wheel CO2, 2.67 kg/L (EN 16258)")
    tonne_km: Figure
    idle_s: Figure = Field(description="stationary with the engine on, PTO / working time excluded")
    idle_share: Figure = Field(description="idle time / engine-on time (PTO / working time excluded)")
    idle_fuel_l: Figure
    pto_s: Figure = Field(description="stationary engine-on time with the PTO engaged (FMS PTO state)")
    working_s: Figure = Field(
        description="stationary engine-on time classified as working (no PTO signal; fuel rate / engine torque)"
    )
    state_a_share: dict[str, Figure] = Field(description="Group A shares of engine-on time")
    state_b_share: dict[str, Figure] = Field(description="Group B shares of driving time (needs pedal, brake, cruise)")
    state_b_distance_share: dict[str, Figure] = Field(description="Group B shares of distance")
    speed_pdf: list[float] = Field(description="PDF of speed given non-zero speed, per m/s")
    accel_pdf: list[float] = Field(description="PDF of acceleration, per m/s²")
    pedal_pdf: list[float] = Field(description="PDF of pedal given non-zero pedal, per % ([] when not measured)")
    speed_pedal_pdf: list[list[float]] = Field(
        description="bivariate PDF [speed bin][pedal bin] given non-zero pedal ([] when not measured)"
    )
    cruise_speed_pdf: list[float] = Field(
        description="cruise density vs speed given non-zero speed; the area is the cruise share of moving time "
        "([] when not measured)"
    )
    cruise_accel_pdf: list[float] = Field(description="cruise density vs acceleration ([] when not measured)")
    cruise_share_time: Figure = Field(description="cruise engaged (not braking), share of driving time")
    cruise_share_by_band: dict[str, Figure] = Field(description="cruise share of distance per speed band")
    high_pedal_high_speed_share: Figure = Field(description="share of driving time with pedal > 90 % above 72 km/h")
    harsh_accel_per_100km: Figure = Field(description="accelerations > 1.5 m/s² for ≥ 0.5 s, per 100 km")
    harsh_brake_per_100km: Figure = Field(description="decelerations > 2 m/s² for ≥ 0.5 s, per 100 km")
    band_distance_share: dict[str, Figure] = Field(description="urban (<50 km/h), rural, motorway (>80 km/h) shares")
    mass: MassStatistics
    coverage: dict[str, Figure] = Field(
        default_factory=dict, description="share of driving time (distance, trips) each signal was logged for"
    )


class Finding(BaseModel):
    """A coaching item: what to change, the estimated saving and the evidence behind it."""

    kind: Literal["cruise_control", "high_pedal", "idling", "harsh_braking", "harsh_acceleration"]
    status: FigureStatus = Field("measured", description="measured, or estimated (idling without a PTO signal)")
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
    fuel_used_l: Figure
    n_trips: int
    l_per_100km: Figure


class SubScore(BaseModel):
    """One sub-score of the driver score: 0–100, linear between ``best`` (100) and ``worst`` (0) of its figure."""

    score: Figure
    figure: str = Field(description="the measured figure behind it")
    input: Figure = Field(description="that figure's value")
    best: float
    worst: float
    weight: float
    description: str


class DifficultySubScore(BaseModel):
    """How the difficulty adjustment moved one sub-score's figure."""

    input_adjustment: float = Field(description="added to the figure: −β·(driver's covariates − fleet's)")
    input_adjustment_se: float | None = Field(description="standard error of input_adjustment (null: unknown)")
    adjusted_input: float
    adjusted_score: float
    coefficients: dict[str, float] = Field(description="within-driver slope β per covariate (figure per unit)")


class DifficultyAdjustment(BaseModel):
    """The score on the fleet's average work (pipelines/fleet/difficulty.py documents the model)."""

    adjusted_score: Figure = Field(description="score of the difficulty-adjusted figures (estimated); null: why not")
    adjustment: Figure = Field(description="adjusted score minus score (estimated)")
    inputs: dict[str, Figure] = Field(
        description="the driver's difficulty: mean gross mass [t], urban share of distance, stops per km"
    )
    fleet_reference: dict[str, float] = Field(description="the fleet's mean of the same covariates")
    n_trips: int = Field(description="the driver's trips with every covariate (measured mass)")
    fleet_n_trips: int = Field(description="the fleet's trips the slopes were fitted on")
    sub_scores: dict[str, DifficultySubScore]
    method: str


class SpeedLimitSource(BaseModel):
    """Which limit the overspeed sub-score was measured against."""

    source: Literal["configured", "osm_maxspeed", "osm_maxspeed+configured"]
    osm_share: float | None = Field(description="share of driving time with an OSM limit (map-matched)")
    osm_tagged_share: float | None = Field(description="of that, the share on ways with a maxspeed tag")
    configured_kmh: float = Field(description="the configured truck limit (report_speed_limit_kmh)")
    note: str


class DriverScore(BaseModel):
    """The driver score 0–100 (pipelines/fleet/driver_score.py documents every formula)."""

    score: Figure = Field(description="weighted mean of the measured sub-scores; reason names those left out")
    sub_scores: dict[str, SubScore]
    left_out: dict[str, str] = Field(description="sub-scores left out because their signal was not measured")
    change: Figure = Field(description="score minus the score of the previous period of equal length")
    previous_period: Period | None
    speed_limit_kmh: float = Field(description="limit of the overspeed sub-score (setting report_speed_limit_kmh)")
    speed_limit_source: SpeedLimitSource | None = None
    method: str
    difficulty: DifficultyAdjustment | None = Field(None, description="the score adjusted for the work's difficulty")


class ReportPublic(BaseModel):
    """A driver, truck or fleet report over a period."""

    subject: Subject
    period: Period
    has_data: bool
    message: str | None = Field(description="why the report is empty, when it is")
    figures: Figures
    adjusted_l_per_100km: Figure = Field(description="mass-and-route-adjusted fuel figure the ranking uses")
    expected_fuel_l: float | None = Field(description="fuel the fleet's average driving would use on this work")
    band_fuel_per_tkm: dict[str, float] = Field(description="fleet fuel per tonne-km per speed band [L/(t·km)]")
    edges: dict[str, list[float]] = Field(description="histogram bin edges (speed m/s, accel m/s², pedal %)")
    findings: list[Finding]
    roundabouts: Roundabouts
    comparison: Comparison | None
    weekly: list[WeekFuel] | None = None
    score: DriverScore | None = Field(None, description="driver reports: the driver score and its change")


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
    distance_km: Figure
    fuel_used_l: Figure
    l_per_100km: Figure
    l_per_100tkm: Figure
    adjusted_l_per_100km: Figure
    mean_mass_kg: Figure
    band_distance_share: dict[str, Figure]
    idle_share: Figure
    cruise_share_time: Figure
    high_pedal_high_speed_share: Figure
    harsh_accel_per_100km: Figure
    harsh_brake_per_100km: Figure
    score: Figure = Field(description="driver score 0–100 (see DriverScore)")
    score_change: Figure = Field(description="change against the previous period of equal length")
    sub_scores: dict[str, Figure]
    adjusted_score: Figure | None = Field(None, description="the difficulty-adjusted score (estimated)")


class RankingPublic(BaseModel):
    """The fleet's drivers ranked on the adjusted fuel figure (lowest first) or on the score (highest first)."""

    fleet_id: int
    period: Period
    has_data: bool
    message: str | None
    fleet_l_per_100km: Figure
    band_fuel_per_tkm: dict[str, float]
    comparability: Comparability
    drivers: list[RankedDriver]
    weekly: list[WeekFuel]
    sort: Literal["adjusted_fuel", "score", "adjusted_score"] = "adjusted_fuel"
    previous_period: Period | None = None


class NamedRef(BaseModel):
    id: int
    name: str


class MePublic(BaseModel):
    """Who the token belongs to, and the fleet's drivers and trucks (for the dashboard)."""

    role: str
    fleet_id: int | None
    drivers: list[NamedRef]
    trucks: list[NamedRef]
