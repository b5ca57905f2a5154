"""Real drives through the user's path (issue 16 item 8): ``haulwise replay`` / ``haulwise import-can``, the worker
running the pipeline, ``haulwise pipeline show``.

* The 28 DrivePlotR car drives (phone GPS + IMU at 1 Hz, Iowa/Nebraska; :mod:`pipelines.iotools.driveplotr`):
  distance within 2 % of the source's own figure; a phone-only trip has no fuel, gears or measured mass, each
  missing with its reason (never a 0); the junction events of the no-map detector checked for plausibility
  against the drive's gyroscope, which the pipeline is not given. There is no OSM extract of Iowa/Nebraska
  here, so junctions against a map are skipped with that reason.
* The CSS Electronics CANedge MF4 log of an idling truck (127 s): stationary with the engine on — idle time,
  no distance.
"""

from __future__ import annotations

import json

import httpx
import numpy as np
import pytest

from pipelines import DATA_DIR
from pipelines.iotools.driveplotr import drive_references, load_table, read_driveplotr
from pipelines.tripdata import from_columns, write_long_csv
from service.cli import main

pytestmark = pytest.mark.slow

#: plausibility floors of the no-map junction detector on these drives (measured 82 % and 77 % when this test
#: was written; a floor against regressions, not the issue's precision/recall targets, which need a map)
MIN_EVENTS_AT_A_GYRO_TURN = 0.70
MIN_GYRO_TURNS_WITH_AN_EVENT = 0.60


def _show(trip_id: int, capsys: pytest.CaptureFixture[str]) -> dict:
    assert main(["pipeline", "show", str(trip_id), "--json"]) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def _yaw_change_deg(t: np.ndarray, gyro_z_dps: np.ndarray, tc: np.ndarray, half_s: float) -> np.ndarray:
    """|∫ gyro_z dt| over [tc − half_s, tc + half_s] [deg] (steps over an outage count 1.5 s at most)."""
    g = np.nan_to_num(gyro_z_dps)
    yaw = np.concatenate(([0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * np.minimum(np.diff(t), 1.5))))
    return np.abs(np.interp(tc + half_s, t, yaw) - np.interp(tc - half_s, t, yaw))


def test_driveplotr_drives_through_replay_and_the_pipeline(live_url, fleet, env_settings, tmp_path, capsys) -> None:
    drives = read_driveplotr()
    refs = drive_references()
    # one long CSV of all 28 drives (each opened and closed by its ignition events), posted like a logger
    cols: dict[str, tuple[list[float], list[float]]] = {}
    for tr in drives.values():
        for name, s in tr.signals.items():
            c = cols.setdefault(name, ([], []))
            c[0].extend(s.t_s.tolist())
            c[1].extend(s.values.tolist())
    path = tmp_path / "driveplotr.csv"
    write_long_csv(from_columns(cols), path)
    assert main(["replay", str(path), "--url", live_url, "--device-key", fleet.device_key, "--json"]) == 0
    sent = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert sent["rejected"] == 0 and sent["accepted"] == sent["packets"]
    assert main(["worker", "--once"]) == 0  # runs the queued pipelines of the trips the ignition-off closed
    capsys.readouterr()
    trips = httpx.get(f"{live_url}/v1/trips", params={"limit": 1000}, headers=fleet.h(fleet.manager)).json()
    assert len(trips) == len(drives) == 28
    by_start = {round(r.t_start_s): d for d, r in refs.items()}
    table = load_table()
    n_ev = n_ev_turn = n_turns = n_turns_found = 0
    for tp in trips:
        drive = by_start[round(tp["start_s"])]
        ref = refs[drive]
        doc = _show(tp["id"], capsys)
        assert doc["status"] == "done", doc
        s = doc["summary"]
        # distance: the source's GPS speed integrated over its logged steps, and its own per-row distances
        assert s["distance_source"] == "speed_integral"
        assert s["distance_m"] == pytest.approx(ref.speed_integral_m, rel=0.02), drive
        if ref.distance_m > 1000:  # shorter: the source counts a whole second at each end (2.4 % on 44 s)
            assert s["distance_m"] == pytest.approx(ref.distance_m, rel=0.02), drive
        assert len(s["gaps"]) == ref.n_gaps, drive
        # a phone-only trip: no FMS → fuel, gears and mass are missing with their reasons, never 0
        miss = s["missing"]
        assert s["fuel_used_l"] is None and s["l_per_100km"] is None and s["fuel_source"] is None
        assert miss["fuel"]["reason"] == "no_signal"
        assert s["gear_changes"] is None and miss["gears"]["reason"] == "no_signal"
        assert s["mass_method"] == "nominal" and miss["mass"]["reason"] == "assumed_value"
        assert s["improved_mass_kg"] is None and s["eq22_mass_kg"] is None and s["mass_segments"][0]["ci_kg"] is None
        assert miss["states"]["reason"] == "no_signal"  # Group B without pedal
        assert miss["junctions"]["reason"] == "no_map" and s["junction_method"] == "lateral_dynamics"
        assert s["engine_on_source"] == "ignition" and s["engine_on_s"] > 0
        assert sum(v["share"] for v in doc["state_a"].values()) == pytest.approx(1.0, abs=1e-6)
        # junctions without a map, against the drive's gyroscope (not given to the pipeline)
        g = table[table["drive"] == drive]
        t = g["time_cst"].to_numpy(float)
        gz = g["gyro_z"].to_numpy(float)
        ev_t = np.array([e["t_s"] for e in doc["junctions"]], dtype=float)
        n_ev += ev_t.size
        n_ev_turn += int(np.sum(_yaw_change_deg(t, gz, ev_t, 10.0) >= 20.0))
        v = g["speed_mph"].to_numpy(float) * 0.44704
        sharp = np.flatnonzero((_yaw_change_deg(t, gz, t, 10.0) >= 60.0) & (v < 15.0))
        turns = [t[i] for k, i in enumerate(sharp) if k == 0 or t[i] - t[sharp[k - 1]] > 30.0]
        n_turns += len(turns)
        n_turns_found += sum(bool(np.any(np.abs(ev_t - tt) <= 15.0)) for tt in turns)
    print(
        f"DrivePlotR, no map: {n_ev} junction events, {n_ev_turn / n_ev:.0%} at a gyro yaw change ≥ 20° (±10 s); "
        f"{n_turns} gyro turns ≥ 60° below 15 m/s, {n_turns_found / n_turns:.0%} with an event within 15 s"
    )
    assert n_ev_turn / n_ev >= MIN_EVENTS_AT_A_GYRO_TURN
    assert n_turns_found / n_turns >= MIN_GYRO_TURNS_WITH_AN_EVENT


def test_driveplotr_junctions_against_a_map() -> None:
    osm = sorted(p.name for p in (DATA_DIR / "osm").glob("*.osm.pbf"))
    pytest.skip(
        f"no OSM extract of Iowa/Nebraska in pipelines/data/osm ({', '.join(osm)}): map-matched junction counts "
        "of the DrivePlotR drives cannot be checked against a map here"
    )


def test_css_truck_idle_log_through_import_can_and_the_pipeline(engine, fleet, env_settings, capsys) -> None:
    """127 s of an idling truck: one trip, stationary, engine on the whole time — idle time, no distance."""
    assert (
        main(["import-can", str(DATA_DIR / "can/css-truck-idle-j1939.MF4"), "--truck", fleet.registration, "--json"])
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert len(out["trips"]) == 1
    trip_id = out["trips"][0]["trip_id"]
    assert main(["worker", "--once"]) == 0
    capsys.readouterr()
    doc = _show(trip_id, capsys)
    assert doc["status"] == "done", doc
    s = doc["summary"]
    print({k: s.get(k) for k in ("duration_s", "engine_on_s", "distance_m", "distance_source", "fuel_used_l")})
    print({k: v["reason"] for k, v in s["missing"].items()})
    assert 120.0 <= s["duration_s"] <= 130.0
    assert s["engine_on_source"] == "engine_speed" and s["engine_on_s"] >= 0.95 * s["duration_s"]
    assert s["distance_m"] < 1.0 and s["l_per_100km"] is None  # no distance: no consumption per distance
    idle_lph = 3600.0 * s["fuel_used_l"] / s["duration_s"]
    assert s["fuel_source"] is not None and 1.0 < idle_lph < 6.0, idle_lph  # a heavy diesel idles at a few L/h
    a = doc["state_a"]
    assert a["stationary"]["share"] == pytest.approx(1.0, abs=0.01)  # all engine-on time is idle
    assert a["stationary"]["seconds"] >= 0.95 * s["duration_s"] and a["stationary"]["distance_m"] < 1.0
