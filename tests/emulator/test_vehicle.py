"""Physics of the emulated truck against hand calculations (issue 3 acceptance)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from pipelines.emulator.drivers import AGGRESSIVE, NORMAL
from pipelines.emulator.engine import build_engine_map
from pipelines.emulator.vehicle import StopKind, StopPlan, VehicleParams, simulate_drive
from pipelines.truck import DAF_CF85, G_MPS2, RHO_AIR_KGPM3

MASS = 40000.0


def _end_only(length_m: float) -> StopPlan:
    one = np.ones(1)
    return StopPlan(np.array([length_m - 5.0]), np.array([StopKind.END]), 0 * one, one, one, 0 * one, 0 * one, 0 * one)


def _drive(params, style, length_m, limit_mps, grade_rad=0.0, seed=0):
    n = int(length_m) + 1
    grade = np.broadcast_to(np.asarray(grade_rad, dtype=float), (n,)).copy()
    return simulate_drive(
        params,
        style,
        speed_limit_mps=np.full(n, limit_mps),
        curvature_1pm=np.zeros(n),
        grade_rad=grade,
        zone=np.full(n, 3),
        stops=_end_only(length_m),
        mass_kg=MASS,
        rng=np.random.default_rng(seed),
    )


def _before_end(r, length_m, span_m=3000.0, margin_m=1500.0):
    """Rows driven between ``span_m + margin_m`` and ``margin_m`` before the end (clear of the final stop)."""
    s = r.data[:, 1]
    return r.data[(s > length_m - span_m - margin_m) & (s < length_m - margin_m)]


def _steady_speed_from_power(spec, theta):
    """Hand calculation: η P_max = v (m g (sin θ + C_rr cos θ) + ½ ρ C_dA v²)."""

    def f(v):
        res = MASS * G_MPS2 * (np.sin(theta) + spec.crr * np.cos(theta)) + 0.5 * RHO_AIR_KGPM3 * spec.cda_m2 * v * v
        return spec.drivetrain_efficiency * spec.max_power_w - v * res

    return brentq(f, 1.0, 80.0)


@pytest.fixture(scope="module")
def engine():
    return build_engine_map(DAF_CF85)


def test_top_speed_on_3pct_grade_is_the_power_limit(engine):
    params = VehicleParams(DAF_CF85, engine, speed_limiter_mps=np.inf)
    theta = np.arctan(0.03)
    v_hand = _steady_speed_from_power(DAF_CF85, theta)
    r = _drive(params, AGGRESSIVE, 12000, 150 / 3.6, theta)
    last = _before_end(r, 12000)
    v_sim = last[:, 2].mean()
    assert v_sim == pytest.approx(v_hand, rel=0.02)
    w = last[:, 7].mean()
    lo, hi = DAF_CF85.power_band_radps
    assert lo <= w <= hi  # the gearbox found a gear in the power band


def test_top_speed_on_the_flat_is_the_power_limit(engine):
    # a long final drive so that the power-limited top speed falls inside the power band in top gear
    spec = DAF_CF85.with_(final_drive=2.2)
    params = VehicleParams(spec, engine, speed_limiter_mps=np.inf)
    v_hand = _steady_speed_from_power(spec, 0.0)
    w_hand = v_hand * spec.final_drive / spec.wheel_radius_m
    assert spec.power_band_radps[0] < w_hand < spec.power_band_radps[1]
    r = _drive(params, AGGRESSIVE, 60000, 200 / 3.6)
    v_sim = _before_end(r, 60000)[:, 2].mean()
    assert v_sim == pytest.approx(v_hand, rel=0.02)


def test_speed_limiter_caps_the_flat_top_speed(engine):
    params = VehicleParams(DAF_CF85, engine)
    r = _drive(params, AGGRESSIVE, 8000, 200 / 3.6)
    v = _before_end(r, 8000)[:, 2]
    assert v.mean() == pytest.approx(params.speed_limiter_mps, abs=0.5)


def test_zero_to_80_kmh_at_full_pedal_40t(engine):
    params = VehicleParams(DAF_CF85, engine)
    r = _drive(params, AGGRESSIVE, 3000, 120 / 3.6)
    t, v = r.data[:, 0], r.data[:, 2]
    t80 = t[np.argmax(v >= 80 / 3.6)]
    v80 = 80 / 3.6
    # energy bound: kinetic energy at the full wheel power, no losses, no resistance
    t_min = 0.5 * MASS * v80**2 / (DAF_CF85.drivetrain_efficiency * DAF_CF85.max_power_w)
    assert v.max() >= v80
    assert 1.2 * t_min < t80 < 75.0  # real 40 t tractors with ~320 kW: roughly 45–65 s
    pedal = r.data[(v > 15) & (v < 20), 5]
    assert np.median(pedal) > 95  # full pedal


def test_flat_motorway_fuel_at_85kmh_40t(engine):
    params = VehicleParams(DAF_CF85, engine)
    drv = dataclasses.replace(NORMAL, speed_factor=1.0, speed_noise=0.0)
    r = _drive(params, drv, 25000, 85 / 3.6)
    s, fuel, v = r.data[:, 1], r.data[:, 14], r.data[:, 2]
    sel = (s > 5000) & (s < 23000)
    assert v[sel].mean() * 3.6 == pytest.approx(85, abs=1.5)
    l_per_100km = (fuel[sel][-1] - fuel[sel][0]) / (s[sel][-1] - s[sel][0]) * 1e5
    assert 28.0 <= l_per_100km <= 38.0


def test_cruise_control_holds_speed_on_a_gentle_grade(engine):
    params = VehicleParams(DAF_CF85, engine)
    drv = dataclasses.replace(NORMAL, speed_factor=1.0, cruise_motorway=5.0)
    n = 20001
    x = np.arange(n)
    grade = np.arctan(0.015 * np.sin(2 * np.pi * x / 4000.0))  # ±1.5 % rolling road
    r = _drive(params, drv, n - 1, 80 / 3.6, grade)
    cruise = r.data[:, 8] > 0.5
    assert cruise.mean() > 0.5
    # samples at least 10 s after each engagement
    since = np.zeros(cruise.shape[0])
    for k in range(1, cruise.shape[0]):
        since[k] = since[k - 1] + 0.05 if cruise[k] else 0.0
    settled = cruise & (since >= 10.0)
    assert settled.sum() > 10000
    err_kmh = (r.data[settled, 2] - r.data[settled, 28]) * 3.6
    assert np.max(np.abs(err_kmh)) <= 1.0


def test_braking_to_a_stop_and_force_balance(engine):
    """Newton's law holds in the recorded truth: m a = F_t,road − aero − roll − grade − brakes."""
    params = VehicleParams(DAF_CF85, engine)
    r = _drive(params, NORMAL, 3000, 60 / 3.6, np.arctan(0.01))
    d = r.data
    m, a = d[:, 15], d[:, 3]
    rhs = d[:, 12] - d[:, 22] - d[:, 23] - d[:, 24] - d[:, 10] - d[:, 11]
    moving = d[:, 2] > 1.0
    np.testing.assert_allclose(m[moving] * a[moving], rhs[moving], atol=1.0)
    assert r.completed and d[-1, 2] < 0.5


@settings(max_examples=15, deadline=None)
@given(
    grade_pct=st.floats(-4.0, 4.0),
    mass_t=st.floats(15.0, 44.0),
    limit_kmh=st.floats(30.0, 100.0),
    seed=st.integers(0, 2**31),
)
def test_any_flat_or_graded_drive_obeys_newton_and_the_limits(engine, grade_pct, mass_t, limit_kmh, seed):
    params = VehicleParams(DAF_CF85, engine)
    n = 2001
    stops = _end_only(n - 1)
    r = simulate_drive(
        params,
        NORMAL,
        speed_limit_mps=np.full(n, limit_kmh / 3.6),
        curvature_1pm=np.zeros(n),
        grade_rad=np.full(n, np.arctan(grade_pct / 100)),
        zone=np.full(n, 3),
        stops=stops,
        mass_kg=mass_t * 1000,
        rng=np.random.default_rng(seed),
    )
    d = r.data
    assert r.completed
    moving = d[:, 2] > 1.0
    rhs = d[:, 12] - d[:, 22] - d[:, 23] - d[:, 24] - d[:, 10] - d[:, 11]
    np.testing.assert_allclose(d[moving, 15] * d[moving, 3], rhs[moving], atol=1.0)
    assert np.all(d[:, 7] <= DAF_CF85.max_engine_speed_radps + 1e-9)
    assert np.all(d[:, 6] <= engine.full_torque(d[:, 7]) + 1e-6)
    assert np.all(np.diff(d[:, 14]) >= 0)  # fuel only accumulates
    assert np.all(d[:, 2] <= params.speed_limiter_mps + 1.5)


def test_bad_parameters_name_the_field(engine):
    with pytest.raises(ValueError, match="launch_gear"):
        VehicleParams(DAF_CF85, engine, launch_gear=13)
    with pytest.raises(ValueError, match="pedal_max_pct"):
        dataclasses.replace(NORMAL, pedal_max_pct=120.0)
    with pytest.raises(ValueError, match="decel_mps2"):
        dataclasses.replace(NORMAL, decel_mps2=-1.0)
    with pytest.raises(ValueError, match=r"StopPlan\.kind"):
        StopPlan(np.zeros(2), np.zeros(1, dtype=np.int64), *(np.zeros(2) for _ in range(6)))
    with pytest.raises(ValueError, match="mass_kg"):
        simulate_drive(
            VehicleParams(DAF_CF85, engine),
            NORMAL,
            speed_limit_mps=np.ones(10),
            curvature_1pm=np.zeros(10),
            grade_rad=np.zeros(10),
            zone=np.zeros(10, dtype=np.int64),
            stops=_end_only(9.0),
            mass_kg=0.0,
            rng=np.random.default_rng(0),
        )
    from pipelines.emulator.drivers import style

    with pytest.raises(ValueError, match="reckless"):
        style("reckless")


def test_the_core_reads_its_parameter_packs_by_the_names_the_dataclasses_give(engine):
    """The kernel reads the driver and vehicle packs through named slots (D_*, P_*): each slot must hold the field
    its name says, so a field added or reordered in a dataclass cannot shift what the kernel reads."""
    from pipelines.emulator import drivers, vehicle

    numeric = [f.name for f in dataclasses.fields(AGGRESSIVE)][1:]  # after the style's name
    packed = AGGRESSIVE.as_array()
    for name in dir(drivers):
        if name.startswith("D_"):
            field = name[2:].lower()
            assert numeric.index(field) == getattr(drivers, name), name
            assert packed[getattr(drivers, name)] == getattr(AGGRESSIVE, field)
    params = VehicleParams(DAF_CF85, engine)
    p = params.as_array()
    assert p[vehicle.P_CRR] == DAF_CF85.crr and p[vehicle.P_CDA_M2] == DAF_CF85.cda_m2
    assert p[vehicle.P_WHEEL_RADIUS_M] == DAF_CF85.wheel_radius_m and p[vehicle.P_FINAL_DRIVE] == DAF_CF85.final_drive
    assert p[vehicle.P_IDLE_RADPS] == engine.idle_radps and p[vehicle.P_LIMITER_MPS] == params.speed_limiter_mps
    assert p[vehicle.P_LAUNCH_IDX] == params.launch_gear - 1 and p[vehicle.P_PTO_SPEED_RADPS] == params.pto_speed_radps
    assert p.shape[0] == 1 + max(getattr(vehicle, n) for n in dir(vehicle) if n.startswith("P_"))
    slots = [getattr(vehicle, n) for n in dir(vehicle) if n.startswith("ST_")]
    assert len(set(slots)) == len(slots) and max(slots) < vehicle._NSTATE
    cols = {getattr(vehicle, n): n[4:].lower() for n in dir(vehicle) if n.startswith("OUT_")}
    assert [cols[i] for i in range(len(cols))] == list(vehicle.CORE_COLUMNS)
