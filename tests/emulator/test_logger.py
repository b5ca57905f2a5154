"""The emulated logger: Table 2-1 rates, quantisation, noise levels, ignition, gaps and the flaky link."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.emulator.logger import transmit
from pipelines.packets import packetize
from pipelines.signals import SIGNALS, STREAMED_SIGNALS
from pipelines.tripdata import RawTrip, SignalSeries


def _truth_at(trip, t, col):
    df = trip.truth.samples
    return np.interp(t, df["t_s"].to_numpy(), df[col].to_numpy())


def test_every_signal_at_its_native_rate(small_trip):
    raw = small_trip.raw
    assert set(raw.signals) == set(SIGNALS)
    for name in STREAMED_SIGNALS:
        t = raw.signals[name].t_s
        dt = np.diff(t)
        assert np.all(dt >= 0), name
        # median interval = 1 / rate (gaps removed samples, jitter is tiny)
        assert np.median(dt) == pytest.approx(1.0 / SIGNALS[name].rate_hz, rel=0.02), name
        v = raw.signals[name].values
        assert np.all((v >= SIGNALS[name].lo) & (v <= SIGNALS[name].hi)), name


def test_ignition_on_at_start_off_at_end(small_trip):
    ign = small_trip.raw.signals["ignition"]
    assert ign.values.tolist() == [1.0, 0.0]
    assert ign.t_s[0] <= small_trip.raw.t_start_s and ign.t_s[-1] >= small_trip.raw.t_end_s


@pytest.mark.parametrize(
    ("name", "step"),
    [
        ("fuel_used_lowres", 0.5),
        ("fuel_used_hr", 0.001),
        ("accel_pedal", 1.0),
        ("engine_speed", 0.125),
        ("wheel_speed", 1 / 256),
        ("distance_hr", 5.0),
    ],
)
def test_quantisation_steps(small_trip, name, step):
    v = small_trip.raw.signals[name].values
    q = v / step
    np.testing.assert_allclose(q, np.round(q), atol=1e-6)
    if name.startswith("fuel_used"):
        assert np.all(np.diff(v) >= 0) and np.unique(np.diff(v)[np.diff(v) > 0]).min() >= step - 1e-9


def test_fuel_totals_track_the_true_fuel(small_trip):
    s = small_trip.raw.signals["fuel_used_hr"]
    true = _truth_at(small_trip, s.t_s, "fuel_used_l")
    offset = s.values - true
    assert np.ptp(offset) <= 0.0011  # floor to 0.001 L of a constant lifetime offset


def test_gps_noise_metres_and_poor_altitude(small_trip):
    from pipelines.emulator.roads import to_local

    route = small_trip.route
    lat, lon = small_trip.raw.signals["latitude"], small_trip.raw.signals["longitude"]
    x, y = to_local(lat.values, lon.values, route.origin_lat_deg, route.origin_lon_deg)
    s = _truth_at(small_trip, lat.t_s, "distance_m")
    ex = x - np.interp(s, route.s_m, route.x_m)
    ey = y - np.interp(s, route.s_m, route.y_m)
    err = np.hypot(ex, ey)
    assert 1.0 < np.sqrt(np.mean(err**2)) < 10.0
    alt = small_trip.raw.signals["altitude"]
    alt_err = alt.values - np.interp(_truth_at(small_trip, alt.t_s, "distance_m"), route.s_m, route.road_elevation_m)
    assert np.sqrt(np.mean(alt_err**2)) > 3.0  # too poor for a gradient (§2.2.3)


def test_accelerometer_follows_path_curvature_and_gravity(small_trip):
    imu = small_trip.raw.signals["accel_lat"]
    truth = _truth_at(small_trip, imu.t_s, "accel_lat_mps2")
    resid = imu.values - truth
    assert 0.1 < resid.std() < 0.8  # phone vibration noise
    # a 1 s mean removes the noise and leaves v²κ
    k = 100
    sm = np.convolve(imu.values, np.ones(k) / k, "valid")
    tr = np.convolve(truth, np.ones(k) / k, "valid")
    assert np.corrcoef(sm, tr)[0, 1] > 0.9
    vert = small_trip.raw.signals["accel_vert"].values
    assert np.mean(vert) == pytest.approx(9.81, abs=0.05)


def test_gross_weight_is_noisy_but_centred_on_the_true_mass(small_trip):
    gw = small_trip.raw.signals["gross_weight"]
    true = _truth_at(small_trip, gw.t_s, "mass_kg")
    err = gw.values - true
    assert abs(np.mean(err)) < 600
    assert 400 < err.std() < 3000
    axles = sum(small_trip.raw.signals[f"axle{i}_weight"].values for i in (1, 2, 3))
    assert np.mean(axles - true) == pytest.approx(0, abs=600)


def test_gaps_remove_samples(small_trip):
    gaps = small_trip.truth.summary["gaps"]
    assert gaps
    for g in gaps:
        for name in STREAMED_SIGNALS:
            t = small_trip.raw.signals[name].t_s
            assert not np.any((t >= g["t_start_s"] + 0.01) & (t < g["t_end_s"] - 0.01))


def _pk_trip(n: int) -> RawTrip:
    t = 1.49e9 + np.arange(n, dtype=np.float64)
    return RawTrip(
        {
            "wheel_speed": SignalSeries(t, np.arange(n, dtype=np.float64)),
            "ignition": SignalSeries(t[[0, -1]], np.array([1.0, 0.0])),
        }
    )


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 400), seed=st.integers(0, 2**32 - 1), p=st.floats(0, 1), dup=st.floats(0, 1))
def test_transmit_delivers_every_packet_unchanged(n, seed, p, dup):
    packets = packetize(_pk_trip(n), packet_s=5.0)
    out = transmit(packets, np.random.default_rng(seed), p_drop_link=p, p_duplicate=dup)
    by_seq = {pk["seq"]: pk for pk in packets}
    assert {pk["seq"] for pk in out} == set(by_seq)
    for pk in out:
        assert pk == by_seq[pk["seq"]]


def test_transmit_reorders_and_duplicates_when_the_link_drops():
    packets = packetize(_pk_trip(3000), packet_s=5.0)
    out = transmit(packets, np.random.default_rng(1), p_drop_link=0.1, p_duplicate=0.3)
    seqs = [pk["seq"] for pk in out]
    assert len(seqs) > len(set(seqs))  # duplicates
    assert any(b < a for a, b in itertools.pairwise(seqs))  # out of order


def test_transmit_rejects_bad_probabilities():
    with pytest.raises(ValueError, match="p_drop_link"):
        transmit([], np.random.default_rng(0), p_drop_link=1.5)
