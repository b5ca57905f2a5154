"""Fleets: config validation, trip identity and truth schema, determinism, the two driving styles."""

from __future__ import annotations

import datetime as dt
import json
import re

import numpy as np
import pandas as pd
import pytest

from pipelines.archive import read_archive
from pipelines.emulator.fleet import FleetConfig, simulate_fleet, write_fleet
from pipelines.tripdata import read_long_csv

from .conftest import SMALL


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"trucks": -1}, "trucks"),
        ({"days": 0}, "days"),
        ({"seed": -3}, "seed"),
        ({"styles": ("reckless",)}, "reckless"),
        ({"styles": ()}, "styles"),
        ({"motorway_km": -2.0}, "motorway_km"),
        ({"trips_per_day": (3, 1)}, "trips_per_day"),
        ({"osm_path": "/nonexistent/x.osm.pbf"}, "osm_path"),
    ],
)
def test_invalid_config_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        FleetConfig(**kwargs)


def test_unreadable_osm_file_is_rejected(tmp_path):
    bad = tmp_path / "bad.osm.pbf"
    bad.write_bytes(b"\x00garbage" * 10)
    with pytest.raises(ValueError, match="osm_path"):
        FleetConfig(osm_path=str(bad))


def test_trip_identity_truth_and_mass_drop(small_trip):
    t = small_trip
    assert re.fullmatch(r"\d{4}\.\d{2}\.\d{2}-\d+", t.trip_code)
    s = t.truth.summary
    json.dumps(s)  # JSON-serialisable
    for key in (
        "truck",
        "driver",
        "style",
        "trip_code",
        "weighbridge_mass_kg",
        "mass_profile",
        "payload_drops",
        "fuel_used_l",
        "distance_m",
        "duration_s",
        "crossings",
    ):
        assert key in s
    assert 30000 <= s["weighbridge_mass_kg"] <= 44000
    assert s["payload_drops"] and s["payload_drops"][0]["mass_after_kg"] < s["payload_drops"][0]["mass_before_kg"]
    kinds = {c["kind"] for c in s["crossings"]}
    assert "roundabout" in kinds
    for c in s["crossings"]:
        assert c["t_enter_s"] <= c["t_exit_s"] and c["entry_arm"] != "" and c["distance_m"] >= 0
    for lt in s["lights"]:
        assert lt["stopped"] == (lt["wait_s"] > 0)
    df = t.truth.samples
    assert np.median(np.diff(df["t_s"])) == pytest.approx(0.05)
    assert set(df["state_a"]) <= {"accelerating", "constant", "decelerating", "stationary"}
    assert set(df["state_b"]) <= {"", "braking", "cruise", "accelerator", "coasting"}
    assert s["fuel_used_l"] == pytest.approx(df["fuel_used_l"].iloc[-1] - df["fuel_used_l"].iloc[0])
    assert t.raw.meta["trip_code"] == t.trip_code
    assert callable(t.route.dem.elevation_m)


def test_same_seed_gives_byte_identical_files(tmp_path):
    cfg = FleetConfig(trucks=2, days=1, seed=5, **SMALL)
    a = write_fleet(cfg, tmp_path / "a")
    b = write_fleet(cfg, tmp_path / "b")
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    # fleet.json, 2 trips × (archive, truth json, truth parquet), the network DEM and one DEM per route
    assert files_a == files_b and len(files_a) == 1 + 2 * 3 + 1 + cfg.routes
    for rel in files_a:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    fleet = json.loads((a / "fleet.json").read_text())
    assert [t["style"] for t in fleet["trucks"]] == ["aggressive", "economical"]
    assert fleet["trucks"][0]["spec"]["max_torque_nm"] == 2100.0
    trip0 = fleet["trips"][0]
    raw = read_archive(a / trip0["path"])
    assert raw.meta["trip_code"] == trip0["trip_code"]
    truth = pd.read_parquet(a / trip0["path"].replace(".mcap", ".truth.parquet"))
    assert {"t_s", "speed_mps", "gear", "traction_force_n", "grade_rad", "mass_kg", "state_a", "state_b"} <= set(truth)
    c = write_fleet(FleetConfig(trucks=2, days=1, seed=6, **SMALL), tmp_path / "c")
    assert (c / "fleet.json").read_bytes() != (a / "fleet.json").read_bytes()


def test_csv_format_round_trips_the_raw_trip(tmp_path, small_config, small_trip):
    out = write_fleet(small_config, tmp_path, fmt="csv")
    path = next(out.rglob("*.csv"))
    back = read_long_csv(path)
    for name, s in small_trip.raw.signals.items():  # same config → the same trip (determinism)
        np.testing.assert_array_equal(back.signals[name].t_s, s.t_s)
        np.testing.assert_array_equal(back.signals[name].values, s.values)
    with pytest.raises(ValueError, match="fmt"):
        write_fleet(small_config, tmp_path / "x", fmt="json")  # type: ignore[arg-type]
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_economical_driver_uses_less_fuel_per_roundabout_and_more_cruise():
    """Thesis §2.3.3 / Table 2-7, over a simulated month of two trucks: Driver 2 (economical) uses cruise on ~40 % of
    roundabout distance, Driver 1 never, and less fuel per roundabout crossing; paired by roundabout and direction."""
    cfg = FleetConfig(
        trucks=2,
        days=30,
        seed=21,
        routes=2,
        motorway_km=4.0,
        rural_km=2.0,
        urban_features=4,
        start_date=dt.date(2016, 9, 5),
    )
    rows = []
    cruise_share = {"aggressive": [], "economical": []}
    for trip in simulate_fleet(cfg):
        cruise_share[trip.style].append(trip.truth.summary["cruise_share"])
        for c in trip.truth.summary["crossings"]:
            if c["kind"] == "roundabout":
                rows.append(
                    {
                        "style": trip.style,
                        "key": f"{c['id']}:{c['entry_arm']}>{c['exit_arm']}",
                        "fuel": c["fuel_used_l"],
                        "cruise_m": c["cruise_distance_m"],
                        "dist": c["distance_m"],
                        "jcruise_m": c["junction_cruise_distance_m"],
                        "jdist": c["junction_distance_m"],
                    }
                )
    df = pd.DataFrame(rows)
    per = df.groupby(["key", "style"])["fuel"].mean().unstack().dropna()
    assert len(per) >= 5
    ratio = per["economical"] / per["aggressive"]
    assert ratio.median() < 1.0
    assert (ratio < 1.0).mean() > 0.6  # most roundabouts, not all (traffic differs pass to pass)
    # thesis Table 2-7: up to 7 % less on the most typical pass; over all passes a little more is expected
    assert 0.80 < per["economical"].sum() / per["aggressive"].sum() < 0.99
    share = df.groupby("style")[["cruise_m", "dist", "jcruise_m", "jdist"]].sum()
    on_ring = share["jcruise_m"] / share["jdist"]  # share of the roundabout distance driven on cruise
    assert on_ring["aggressive"] == 0.0  # Driver 1 never engages cruise on a roundabout
    assert 0.25 < on_ring["economical"] < 0.6  # Driver 2: about 40 %
    border = share["cruise_m"] / share["dist"]
    assert border["economical"] > 5 * border["aggressive"]
    assert np.mean(cruise_share["economical"]) > np.mean(cruise_share["aggressive"])


def test_weighbridge_mass_distribution_matches_table_2_8():
    from pipelines.emulator.fleet import draw_weighbridge_mass

    m = draw_weighbridge_mass(np.random.default_rng(0), 20000)
    assert m.min() >= 30000 and m.max() <= 44000
    assert np.mean(m) == pytest.approx(41000, abs=60)
    assert np.std(m) == pytest.approx(1700, rel=0.06)  # clipping at 44 t trims the upper tail slightly


def test_packets_through_a_flaky_link_reassemble_to_the_raw_trip(small_trip):
    """What the lead's ingest receives (packetize → transmit) carries the trip losslessly, whatever the order."""
    from pipelines.emulator.logger import transmit
    from pipelines.packets import packetize

    packets = transmit(packetize(small_trip.raw), np.random.default_rng(3), p_drop_link=0.2, p_duplicate=0.5)
    unique = {p["seq"]: p for p in packets}
    cols: dict[str, list[tuple[list[float], list[float]]]] = {}
    for seq in sorted(unique):
        for name, block in unique[seq]["signals"].items():
            cols.setdefault(name, []).append((block["t"], block["v"]))
        for ev in unique[seq].get("ignition", []):
            cols.setdefault("ignition", []).append(([ev["t"]], [1.0 if ev["on"] else 0.0]))
    for name, series in small_trip.raw.signals.items():
        t = np.concatenate([np.asarray(b[0]) for b in cols[name]])
        v = np.concatenate([np.asarray(b[1]) for b in cols[name]])
        assert t.tobytes() == series.t_s.tobytes() and v.tobytes() == series.values.tobytes(), name


def test_lost_logger_days_keep_the_truth_but_no_data(tmp_path):
    from pipelines.emulator.logger import LoggerConfig

    cfg = FleetConfig(trucks=1, days=2, seed=5, logger=LoggerConfig(p_day_lost=1.0), **SMALL)
    out = write_fleet(cfg, tmp_path)
    fleet = json.loads((out / "fleet.json").read_text())
    assert all(t["logged"] is False and t["path"] is None for t in fleet["trips"])
    assert not list(out.rglob("*.mcap")) and len(list(out.rglob("*.truth.json"))) == len(fleet["trips"])
    with pytest.raises(ValueError, match="p_day_lost"):
        LoggerConfig(p_day_lost=1.5)
