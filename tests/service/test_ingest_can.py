"""Raw FMS CAN frames through the ingest API (issue 11): decode on ingest, keep raw, re-decode."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.can.encode import encode_trip
from pipelines.can.frames import frames_to_wire, frames_window
from pipelines.emulator.fleet import FleetConfig, simulate_fleet
from pipelines.signals import SIGNALS
from pipelines.tripdata import RawTrip

URL = "/v1/ingest/packets"
#: wire resolution of each FMS signal in the project DBC (FMS-Standard scalings, issue 11)
RESOLUTION = {
    "wheel_speed": 1 / 256,
    "engine_speed": 0.125,
    "accel_pedal": 0.4,
    "engine_torque": 1.0,
    "engine_load": 1.0,
    "fuel_rate": 0.05,
    "coolant_temp": 1.0,
    "ambient_temp": 0.03125,
    "brake_switch": 0.0,
    "cruise_active": 0.0,
    "clutch_switch": 0.0,
}


@pytest.fixture(scope="module")
def short_trip() -> RawTrip:
    cfg = FleetConfig(
        trucks=1, days=1, seed=5, trips_per_day=(1, 1), motorway_km=1, rural_km=1, urban_features=1, routes=1
    )
    raw = next(iter(simulate_fleet(cfg))).raw
    t0 = raw.t_start_s
    return RawTrip({n: s.window(t0, t0 + 120) for n, s in raw.signals.items()}, raw.meta)


def can_packets(trip: RawTrip, packet_s: float = 10.0, with_driver: bool = True) -> list[dict]:
    if not with_driver:
        trip = RawTrip(trip.signals, {k: v for k, v in trip.meta.items() if k != "driver"})
    frames = encode_trip(trip, np.random.default_rng(0)).sorted_by_time()
    t0, t1 = trip.t_start_s, trip.t_end_s
    out, seq, t = [], 0, t0
    while t <= t1:
        w = frames_window(frames, t, t + packet_s)
        if len(w):
            out.append({"seq": seq, "can_frames": frames_to_wire(w)})
            seq += 1
        t += packet_s
    return out


def test_can_frames_decode_to_the_same_signals_as_the_decoded_packets(client, fleet, short_trip):
    for pkt in can_packets(short_trip):
        r = client.post(URL, json=pkt, headers=fleet.dev)
        assert r.status_code == 201, r.text
        assert r.json()["can"]["frames"] > 0
    trip_id = client.get("/v1/trips", headers=fleet.h(fleet.manager)).json()[0]["id"]
    got = client.get(f"/v1/trips/{trip_id}/samples", headers=fleet.h(fleet.manager)).json()["signals"]
    for name, res in RESOLUTION.items():
        orig = short_trip.signals[name]
        assert name in got, name
        t = np.asarray(got[name]["t"])
        v = np.asarray(got[name]["v"])
        # compare at the frames' times with the logger's own value there (previous-sample hold)
        idx = np.clip(np.searchsorted(orig.t_s, t, side="right") - 1, 0, len(orig) - 1)
        expected = orig.values[idx]
        ok = np.abs(v - expected) <= max(res, 1e-9) + 1e-9
        assert ok.mean() > 0.99, (name, float(np.abs(v - expected).max()), SIGNALS[name].wire_unit)


def test_bad_frames_are_counted_and_valid_ones_kept(client, fleet, engine, short_trip):
    pkt = can_packets(short_trip)[0]
    cf = pkt["can_frames"]
    n_valid = len(cf["t"])
    cf["t"] += [cf["t"][0], cf["t"][0], cf["t"][0]]
    cf["id"] += [2**30, -1, cf["id"][0]]
    cf["data"] += ["00" * 8, "00" * 8, "00" * 9]  # bad id, bad id, DLC 9
    r = client.post(URL, json=pkt, headers=fleet.dev)
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["can"]["invalid"] == 3 and body["can"]["frames"] == n_valid
    reasons = " ".join(x["reason"] for x in body["can_rejects"])
    assert "identifier" in reasons and "DLC" in reasons
    from sqlalchemy import func, select

    from service.db import session_scope
    from service.models import CanBlock

    with session_scope(engine) as s:
        assert s.scalar(select(func.sum(CanBlock.n))) == n_valid
    # structurally wrong can_frames reject the packet, nothing stored
    r = client.post(URL, json={"seq": 99, "can_frames": {"t": [1.0]}}, headers=fleet.dev)
    assert r.status_code == 422 and r.json()["details"][0]["field"] == "can_frames"


def test_redecode_rebuilds_signals_and_reassembles_split_driver_id(client, fleet, engine, short_trip):
    from pipelines.can.encode import identification_frames
    from pipelines.can.frames import concat_frames
    from service.db import session_scope
    from service.ingest.service import redecode_trip

    t0 = short_trip.t_start_s
    di = identification_frames(0xFE6B, "NB12345678*", t0 + 9.9, 0x17)  # BAM spans the packet boundary
    base = can_packets(short_trip, with_driver=False)
    first, second = frames_window(di, None, t0 + 10.0), frames_window(di, t0 + 10.0, None)
    assert len(first) and len(second)
    from pipelines.can.frames import frames_from_wire

    def add(pkt: dict, extra) -> dict:
        f = concat_frames([frames_from_wire(pkt["can_frames"])[0], extra])
        return {"seq": pkt["seq"], "can_frames": frames_to_wire(f.sorted_by_time())}

    pkts = [add(base[0], first), add(base[1], second), *base[2:4]]
    for p in pkts:
        client.post(URL, json=p, headers=fleet.dev).raise_for_status()
    trip = client.get("/v1/trips", headers=fleet.h(fleet.manager)).json()[0]
    assert trip["driver_id"] == fleet.driver_id  # per-packet decoding could not see the split message
    before = client.get(f"/v1/trips/{trip['id']}/samples?signals=engine_speed", headers=fleet.h(fleet.manager)).json()
    with session_scope(engine) as s:
        out = redecode_trip(s, trip["id"])
    assert out["frames"] > 0 and out["samples"] > 0
    after_trip = client.get(f"/v1/trips/{trip['id']}", headers=fleet.h(fleet.manager)).json()
    assert after_trip["driver_id"] != fleet.driver_id
    after = client.get(f"/v1/trips/{trip['id']}/samples?signals=engine_speed", headers=fleet.h(fleet.manager)).json()
    assert after["signals"]["engine_speed"] == before["signals"]["engine_speed"]


def test_import_can_cli_on_the_real_truck_log(engine, fleet, env_settings, capsys):
    """The real CANedge MDF4 log (idling DAF-class truck) becomes one trip with a plausible idle."""
    from pipelines import DATA_DIR
    from service.cli import main

    rc = main(["import-can", str(DATA_DIR / "can/css-truck-idle-j1939.MF4"), "--truck", fleet.registration, "--json"])
    assert rc == 0
    import json

    out = json.loads(capsys.readouterr().out)
    assert out["frames"] > 40_000 and len(out["trips"]) == 1
    from service.db import session_scope
    from service.trips.repository import read_samples

    with session_scope(engine) as s:
        eng = read_samples(s, out["trips"][0]["trip_id"], ["engine_speed", "wheel_speed"])
    rpm = eng["engine_speed"].values
    assert 500 < np.median(rpm) < 800  # idle
    assert np.all(eng["wheel_speed"].values == 0)
    assert main(["redecode", str(out["trips"][0]["trip_id"])]) == 0
