"""Ingest API: acceptance, idempotency, every rejection, durability of what was accepted."""

from __future__ import annotations

import gzip
import json
import time

import msgpack
import numpy as np
import pytest
from sqlalchemy import func, select

from service.db import session_scope
from service.models import Packet, SampleBlock, Trip
from tests.conftest import make_fleet
from tests.service.factories import make_packet

URL = "/v1/ingest/packets"
FEW = ("wheel_speed", "engine_speed", "accel_pedal", "brake_switch")


def counts(engine) -> tuple[int, int, int]:
    with session_scope(engine) as s:
        return (
            s.scalar(select(func.count()).select_from(Packet)),
            s.scalar(select(func.count()).select_from(SampleBlock)),
            s.scalar(select(func.count()).select_from(Trip)),
        )


@pytest.fixture
def t0() -> float:
    return float(int(time.time()) - 7200)


def test_accepts_every_signal_and_reads_back_exactly(client, fleet, t0):
    rng = np.random.default_rng(1)
    pkt = make_packet(0, t0, rng, ignition_on=True)
    r = client.post(URL, json=pkt, headers=fleet.dev)
    assert r.status_code == 201, r.text
    body = r.json()
    n_expected = sum(len(c["t"]) for c in pkt["signals"].values())
    assert body["status"] == "accepted" and body["samples"] == n_expected and len(body["trip_ids"]) == 1
    trip_id = body["trip_ids"][0]
    got = client.get(f"/v1/trips/{trip_id}/samples", headers=fleet.h(fleet.manager)).json()["signals"]
    for name, col in pkt["signals"].items():
        assert got[name]["t"] == col["t"] and got[name]["v"] == col["v"], name
    assert got["ignition"]["t"] == [t0] and got["ignition"]["v"] == [1.0]


def test_msgpack_binary_and_gzip_give_identical_content(client, fleet, t0):
    rng = np.random.default_rng(2)
    pkt = make_packet(5, t0, rng, signals=FEW)
    doc = dict(pkt)
    doc["signals"] = {n: {k: np.asarray(c[k], "<f8").tobytes() for k in ("t", "v")} for n, c in pkt["signals"].items()}
    body = gzip.compress(msgpack.packb(doc, use_bin_type=True))
    r = client.post(
        URL, content=body, headers={**fleet.dev, "Content-Type": "application/msgpack", "Content-Encoding": "gzip"}
    )
    assert r.status_code == 201, r.text
    # the same content as JSON is recognised as the same packet
    r2 = client.post(URL, json=pkt, headers=fleet.dev)
    assert r2.status_code == 200 and r2.json()["status"] == "duplicate"
    assert r2.json()["packet_id"] == r.json()["packet_id"]


def test_duplicate_retry_is_stored_once_and_conflict_is_409(client, fleet, engine, t0):
    rng = np.random.default_rng(3)
    pkt = make_packet(7, t0, rng, signals=FEW)
    assert client.post(URL, json=pkt, headers=fleet.dev).status_code == 201
    before = counts(engine)
    for _ in range(3):
        r = client.post(URL, json=pkt, headers=fleet.dev)
        assert r.status_code == 200 and r.json()["status"] == "duplicate"
    assert counts(engine) == before
    other = make_packet(7, t0 + 10, rng, signals=FEW)
    r = client.post(URL, json=other, headers=fleet.dev)
    assert r.status_code == 409 and r.json()["details"][0]["field"] == "seq"
    assert counts(engine) == before


def test_out_of_order_packets_form_one_trip_in_time_order(client, fleet, engine, t0):
    rng = np.random.default_rng(4)
    pkts = [make_packet(k, t0 + 10 * k, rng, signals=FEW, ignition_on=k == 0, ignition_off=k == 5) for k in range(6)]
    for k in (3, 0, 5, 1, 4, 2):
        assert client.post(URL, json=pkts[k], headers=fleet.dev).status_code == 201
    trips = client.get("/v1/trips", headers=fleet.h(fleet.manager)).json()
    assert len(trips) == 1
    trip = trips[0]
    assert trip["status"] == "closed" and trip["start_s"] == t0 and trip["end_s"] == t0 + 60
    assert trip["n_packets"] == 6
    got = client.get(f"/v1/trips/{trip['id']}/samples?signals=wheel_speed", headers=fleet.h(fleet.manager)).json()
    expected = np.concatenate([p["signals"]["wheel_speed"]["t"] for p in pkts])
    assert got["signals"]["wheel_speed"]["t"] == expected.tolist()


def test_late_ignition_on_moves_trip_start_back(client, fleet, t0):
    rng = np.random.default_rng(5)
    p0 = make_packet(0, t0, rng, signals=FEW, ignition_on=True)
    p1 = make_packet(1, t0 + 10, rng, signals=FEW)
    assert client.post(URL, json=p1, headers=fleet.dev).status_code == 201
    assert client.post(URL, json=p0, headers=fleet.dev).status_code == 201
    trips = client.get("/v1/trips", headers=fleet.h(fleet.manager)).json()
    assert len(trips) == 1 and trips[0]["start_s"] == t0 and trips[0]["ignition_on_s"] == t0


def _day_start(t: float) -> float:
    return float(int(t) // 86400 * 86400)


def test_trip_codes_several_a_day_and_across_midnight(client, fleet):
    rng = np.random.default_rng(6)
    day = _day_start(time.time()) - 2 * 86400  # two days ago, 00:00 UTC
    starts = [day + 8 * 3600, day + 12 * 3600, day + 23.99 * 3600]  # the last crosses midnight
    seq = 0
    for k, s in enumerate(starts):
        for j in range(2):
            t = s + 30 * j if k < 2 else s + j * 60
            client.post(
                URL,
                json=make_packet(seq, t, rng, signals=FEW, ignition_on=j == 0, ignition_off=j == 1),
                headers=fleet.dev,
            ).raise_for_status()
            seq += 1
    trips = client.get("/v1/trips", headers=fleet.h(fleet.manager)).json()
    import datetime as dt

    d = dt.datetime.fromtimestamp(day, dt.UTC).strftime("%Y.%m.%d")
    assert [t["code"] for t in trips] == [f"{d}-1", f"{d}-2", f"{d}-3"]
    assert trips[2]["end_s"] > day + 86400  # crossed midnight, still one trip of its start day


def test_late_packet_creating_an_earlier_trip_renumbers_the_day(client, fleet):
    rng = np.random.default_rng(7)
    day = _day_start(time.time()) - 86400
    late = make_packet(0, day + 6 * 3600, rng, signals=FEW, ignition_on=True, ignition_off=True)
    first = make_packet(1, day + 9 * 3600, rng, signals=FEW, ignition_on=True, ignition_off=True)
    client.post(URL, json=first, headers=fleet.dev).raise_for_status()
    client.post(URL, json=late, headers=fleet.dev).raise_for_status()
    trips = client.get("/v1/trips", headers=fleet.h(fleet.manager)).json()
    assert [t["start_s"] for t in trips] == [day + 6 * 3600, day + 9 * 3600]
    assert [t["code"][-2:] for t in trips] == ["-1", "-2"]


def test_idle_gap_closes_a_trip_and_opens_the_next(client, fleet, settings, t0):
    rng = np.random.default_rng(8)
    gap = settings.trip_idle_gap_s
    client.post(URL, json=make_packet(0, t0 - gap - 600, rng, signals=FEW), headers=fleet.dev).raise_for_status()
    client.post(URL, json=make_packet(1, t0, rng, signals=FEW), headers=fleet.dev).raise_for_status()
    trips = client.get("/v1/trips", headers=fleet.h(fleet.manager)).json()
    assert [t["status"] for t in trips] == ["closed", "open"]


def test_trip_driver_is_the_assigned_one_at_trip_start(client, engine, global_admin, t0):
    f = make_fleet(engine, "Driverco", "DR-1")
    h = {"Authorization": f"Bearer {global_admin}"}
    d2 = client.post("/v1/admin/drivers", json={"fleet": str(f.fleet_id), "name": "Second"}, headers=h).json()
    client.post(
        "/v1/admin/assignments", json={"truck": "DR-1", "driver": str(d2["id"]), "from_s": t0 + 1000}, headers=h
    ).raise_for_status()
    rng = np.random.default_rng(9)
    client.post(
        URL, json=make_packet(0, t0, rng, signals=FEW, ignition_on=True, ignition_off=True), headers=f.dev
    ).raise_for_status()
    client.post(
        URL, json=make_packet(1, t0 + 2000, rng, signals=FEW, ignition_on=True, ignition_off=True), headers=f.dev
    ).raise_for_status()
    trips = client.get("/v1/trips", headers=f.h(f.manager)).json()
    assert [t["driver_id"] for t in trips] == [f.driver_id, d2["id"]]


# ---------------------------------------------------------------------------------------------- rejections


def _bad(client, fleet, engine, pkt=None, *, content=None, headers=None, status=422):
    before = counts(engine)
    hdrs = {**fleet.dev, **(headers or {})}
    r = client.post(URL, json=pkt, headers=hdrs) if content is None else client.post(URL, content=content, headers=hdrs)
    assert r.status_code == status, r.text
    assert counts(engine) == before, "a rejected packet must store nothing"
    j = r.json()
    assert j["error"] and j["message"]
    return j


@pytest.mark.parametrize(
    "mutate, signal, reason",
    [
        (lambda p: p["signals"].__setitem__("warp_drive", {"t": [1.0], "v": [1.0]}), "warp_drive", "unknown signal"),
        (lambda p: p["signals"]["wheel_speed"]["v"].pop(), "wheel_speed", "unequal length"),
        (lambda p: p["signals"]["wheel_speed"]["v"].__setitem__(3, float("nan")), "wheel_speed", "non-finite"),
        (lambda p: p["signals"]["engine_speed"]["t"].__setitem__(5, 0.0), "engine_speed", "backwards"),
        (lambda p: p["signals"]["wheel_speed"]["t"].__setitem__(-1, time.time() + 86400), "wheel_speed", "future"),
        (lambda p: p["signals"]["accel_pedal"]["v"].__setitem__(2, 140.0), "accel_pedal", "physical range"),
        (lambda p: p["signals"]["wheel_speed"]["v"].__setitem__(1, "fast"), "wheel_speed", "expected a number"),
    ],
)
def test_invalid_samples_rejected_naming_signal_index_reason(client, fleet, engine, t0, mutate, signal, reason):
    rng = np.random.default_rng(10)
    good = make_packet(0, t0, rng, signals=FEW)
    client.post(URL, json=good, headers=fleet.dev).raise_for_status()
    pkt = make_packet(1, t0 + 10, rng, signals=FEW)
    mutate(pkt)
    if reason == "non-finite":
        body = json.dumps(pkt, allow_nan=True).encode()
        j = _bad(client, fleet, engine, content=body, headers={"Content-Type": "application/json"}, status=400)
        assert "malformed JSON" in j["message"]  # NaN is not JSON
        # in msgpack NaN is representable: then it is a non-finite value of that signal
        j = _bad(client, fleet, engine, content=msgpack.packb(pkt), headers={"Content-Type": "application/msgpack"})
    else:
        j = _bad(client, fleet, engine, pkt)
    d = j["details"][0]
    assert d["signal"] == signal and reason in d["reason"]
    if reason not in ("unknown signal", "unequal length"):
        assert isinstance(d["index"], int)
    # the previously accepted packet is intact
    trip = client.get("/v1/trips", headers=fleet.h(fleet.manager)).json()[0]
    assert trip["n_samples"] == sum(len(c["t"]) for c in good["signals"].values())


def test_empty_packet_and_structural_errors(client, fleet, engine):
    assert "empty" in _bad(client, fleet, engine, {"seq": 1, "signals": {}})["message"]
    assert _bad(client, fleet, engine, {"signals": {}})["details"][0]["field"] == "seq"
    assert _bad(client, fleet, engine, {"seq": -1})["details"][0]["field"] == "seq"
    assert _bad(client, fleet, engine, {"seq": 1, "speling": 1})["details"][0]["field"] == "speling"
    assert _bad(client, fleet, engine, [1, 2, 3])["error"] == "invalid_packet"
    _bad(client, fleet, engine, content=b"{not json", headers={"Content-Type": "application/json"}, status=400)
    _bad(client, fleet, engine, content=b"", headers={"Content-Type": "application/json"})


def test_size_limits_and_gzip_bomb(client, fleet, engine, settings):
    big = b"[" + b"1," * (settings.max_body_bytes // 2) + b"1]"
    _bad(client, fleet, engine, content=big, headers={"Content-Type": "application/json"}, status=413)
    bomb = gzip.compress(b" " * (settings.max_decompressed_bytes + 10))
    assert len(bomb) < settings.max_body_bytes
    j = _bad(
        client,
        fleet,
        engine,
        content=bomb,
        headers={"Content-Type": "application/json", "Content-Encoding": "gzip"},
        status=413,
    )
    assert "decompressed" in j["message"]
    _bad(
        client,
        fleet,
        engine,
        content=b"\x1f\x8b garbage",
        headers={"Content-Type": "application/json", "Content-Encoding": "gzip"},
        status=400,
    )


def test_wrong_content_type_or_encoding_415(client, fleet, engine):
    _bad(client, fleet, engine, content=b"seq=1", headers={"Content-Type": "text/plain"}, status=415)
    _bad(
        client,
        fleet,
        engine,
        content=b"{}",
        headers={"Content-Type": "application/json", "Content-Encoding": "br"},
        status=415,
    )


def test_auth_missing_wrong_and_other_trucks_device(client, fleet, engine, t0):
    rng = np.random.default_rng(11)
    pkt = make_packet(0, t0, rng, signals=FEW)
    before = counts(engine)
    assert client.post(URL, json=pkt).status_code == 401
    assert client.post(URL, json=pkt, headers={"X-Device-Key": "hwd_nothere_xyz"}).status_code == 401
    bad_secret = fleet.device_key.rsplit("_", 1)[0] + "_wrongsecret"
    assert client.post(URL, json=pkt, headers={"X-Device-Key": bad_secret}).status_code == 401
    assert client.post(URL, json=pkt, headers={"X-Device-Key": fleet.manager}).status_code == 401
    other = make_fleet(engine, "Other Fleet", "OT-9")
    r = client.post(URL, json={**pkt, "truck": fleet.registration}, headers=other.dev)
    assert r.status_code == 403 and "truck" in r.json()["message"]
    assert counts(engine)[:2] == before[:2]


def test_flood_from_one_device_gets_429_without_hurting_others(engine, settings, t0):
    from fastapi.testclient import TestClient

    from service.app import create_app

    app = create_app(settings.model_copy(update={"rate_limit_packets_per_s": 1.0, "rate_limit_burst": 3}))
    a, b = make_fleet(engine, "Flood A", "FA-1"), make_fleet(engine, "Flood B", "FB-1")
    rng = np.random.default_rng(12)
    with TestClient(app) as c:
        statuses = [
            c.post(URL, json=make_packet(k, t0 + 10 * k, rng, signals=("wheel_speed",)), headers=a.dev)
            for k in range(8)
        ]
        assert [r.status_code for r in statuses[:3]] == [201] * 3
        limited = [r for r in statuses if r.status_code == 429]
        assert limited and all(int(r.headers["Retry-After"]) >= 1 for r in limited)
        assert c.post(URL, json=make_packet(0, t0, rng, signals=("wheel_speed",)), headers=b.dev).status_code == 201
    app.state.engine.dispose()


# ----------------------------------------------------------------------------------------------- tenancy


def test_manager_of_another_fleet_gets_404_not_403(client, fleet, engine, t0):
    rng = np.random.default_rng(13)
    r = client.post(URL, json=make_packet(0, t0, rng, signals=FEW), headers=fleet.dev)
    trip_id = r.json()["trip_ids"][0]
    other = make_fleet(engine, "Rival Logistics", "RV-1")
    for path in (f"/v1/trips/{trip_id}", f"/v1/trips/{trip_id}/samples"):
        assert client.get(path, headers=other.h(other.manager)).status_code == 404
        assert client.get(path, headers=fleet.h(fleet.manager)).status_code == 200
    assert client.get("/v1/trips/999999", headers=fleet.h(fleet.manager)).status_code == 404
    assert client.get("/v1/trips", headers=other.h(other.manager)).json() == []
    assert client.get(f"/v1/trips/{trip_id}").status_code == 401


def test_samples_query_filters_signals_time_and_csv(client, fleet, t0):
    rng = np.random.default_rng(14)
    pkt = make_packet(0, t0, rng, signals=FEW)
    trip_id = client.post(URL, json=pkt, headers=fleet.dev).json()["trip_ids"][0]
    r = client.get(
        f"/v1/trips/{trip_id}/samples",
        params={"signals": "wheel_speed", "from": t0 + 2, "to": t0 + 3},
        headers=fleet.h(fleet.manager),
    )
    t = np.asarray(pkt["signals"]["wheel_speed"]["t"])
    assert r.json()["signals"]["wheel_speed"]["t"] == t[(t >= t0 + 2) & (t <= t0 + 3)].tolist()
    assert set(r.json()["signals"]) == {"wheel_speed"}
    r = client.get(f"/v1/trips/{trip_id}/samples", params={"signals": "nope"}, headers=fleet.h(fleet.manager))
    assert r.status_code == 422 and "signals" in r.json()["message"]
    r = client.get(f"/v1/trips/{trip_id}/samples", params={"from": "yesterday"}, headers=fleet.h(fleet.manager))
    assert r.status_code == 422 and "from" in r.json()["message"]
    csv = client.get(f"/v1/trips/{trip_id}/samples?format=csv", headers=fleet.h(fleet.manager)).text
    assert csv.splitlines()[0] == "time_s,signal,value"
    assert len(csv.splitlines()) == 1 + sum(len(c["t"]) for c in pkt["signals"].values())


@pytest.mark.parametrize(
    "limits, limit_name",
    [
        ({"rate_limit_samples_per_s": 100.0, "rate_limit_samples_burst": 6000.0}, "samples"),
        ({"rate_limit_bytes_per_s": 1000.0, "rate_limit_bytes_burst": 300_000.0}, "bytes"),
    ],
)
def test_device_limits_by_samples_and_bytes_name_the_limit(engine, settings, t0, limits, limit_name):
    """A device is limited by what it costs, not only by its request count (issue 17 item 5)."""
    from fastapi.testclient import TestClient

    from service.app import create_app

    app = create_app(settings.model_copy(update=limits))
    a, b = make_fleet(engine, "Heavy A", "HA-1"), make_fleet(engine, "Heavy B", "HB-1")
    rng = np.random.default_rng(15)
    with TestClient(app) as c:
        first = c.post(URL, json=make_packet(0, t0, rng), headers=a.dev)  # 5,370 samples, ≈ 200 kB of JSON
        assert first.status_code == 201, first.text
        before = counts(engine)
        r = c.post(URL, json=make_packet(1, t0 + 10, rng), headers=a.dev)
        assert r.status_code == 429 and int(r.headers["Retry-After"]) >= 1
        assert r.json()["details"][0]["limit"] == limit_name and limit_name in r.json()["message"]
        assert counts(engine) == before  # nothing stored
        assert c.post(URL, json=make_packet(0, t0, rng), headers=b.dev).status_code == 201  # others unaffected
    app.state.engine.dispose()


def test_a_packet_larger_than_the_samples_burst_is_refused_with_the_reason(engine, settings, t0):
    from fastapi.testclient import TestClient

    from service.app import create_app

    app = create_app(settings.model_copy(update={"rate_limit_samples_burst": 1000.0}))
    rng = np.random.default_rng(16)
    with TestClient(app) as c:
        r = c.post(URL, json=make_packet(0, t0, rng), headers=make_fleet(engine, "Burst", "BU-1").dev)
    assert r.status_code == 413 and "exceeds the burst" in r.json()["message"]
    app.state.engine.dispose()


def test_idle_sweep_closes_the_open_trip_and_a_continuing_packet_reopens_it(client, fleet, engine, env_settings, t0):
    """The worker's sweep closes a trip idle for the gap (with the truck's ingest lock) and queues its
    pipeline; data that continues it later reopens it (the sweep closes it again)."""
    from service.models import Job
    from service.worker import Worker

    rng = np.random.default_rng(17)
    first = client.post(URL, json=make_packet(0, t0, rng, signals=FEW), headers=fleet.dev).json()
    trip_id = first["trip_ids"][0]
    Worker(engine).sweep()
    trip = client.get(f"/v1/trips/{trip_id}", headers=fleet.h(fleet.manager)).json()
    assert trip["status"] == "closed" and trip["end_s"] == trip["last_sample_s"]
    with session_scope(engine) as s:
        assert s.scalar(select(Job.status).where(Job.dedupe_key == f"pipeline:trip:{trip_id}")) == "queued"
    r = client.post(URL, json=make_packet(1, t0 + 10, rng, signals=FEW), headers=fleet.dev)
    assert r.status_code == 201 and r.json()["trip_ids"] == [trip_id]
    trip = client.get(f"/v1/trips/{trip_id}", headers=fleet.h(fleet.manager)).json()
    assert trip["status"] == "open" and trip["n_packets"] == 2
    Worker(engine).sweep()
    assert client.get(f"/v1/trips/{trip_id}", headers=fleet.h(fleet.manager)).json()["status"] == "closed"
