"""Trip attribution does not depend on arrival order (issue 17 item 3), on SQLite and PostgreSQL.

A generator builds the packets of one logger over several ignition cycles — ignition events at a
packet's start or inside it, sent with samples or alone, cycles whose ignition-on or -off was lost,
silences longer than the idle gap inside and between cycles, samples right after an ignition-off.
Its ground truth comes from an oracle written here independently of the service, per sample:
cut the sorted timeline at every ignition-on (before it) and ignition-off (after it); a stretch from
an ignition-on to the next ignition-off is one trip; any other stretch splits at silences longer
than the idle gap. The tests check that in-order arrival gives exactly the oracle's trips and that
every permutation hypothesis draws gives the same trips (spans, events, codes, statuses and the
samples of each trip) as in-order arrival.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.conftest import make_fleet

URL = "/v1/ingest/packets"
GAP = 120.0  # the idle gap of the app under test [s]
T0 = float(int(time.time()) // 86400 * 86400 - 3 * 86400 + 6 * 3600)  # 06:00 three days ago
_names = itertools.count()


@dataclass
class Timeline:
    packets: list[dict[str, Any]]


Pick = Callable[[Sequence[Any]], Any]


def build_timeline(pick: Pick, seed: int, cycles: int) -> Timeline:
    """Packets of one logger over ``cycles`` ignition cycles of 1–4 ten-second packets each; ``pick``
    chooses among options (hypothesis draws or a seeded generator)."""
    rng = np.random.default_rng(seed)
    t = T0
    windows: list[tuple[float, float]] = []
    events: list[tuple[float, bool]] = []
    for _cycle in range(cycles):
        start = t
        for k in range(pick([1, 2, 3, 4])):
            if k and pick([True, False, False, False, False]):
                t += 3 * GAP  # a silence longer than the idle gap inside the cycle
            windows.append((t, t + 10.0))
            t += 10.0
        if pick([True, True, True, False]):  # the ignition-on arrived (at the start or inside the first packet)
            events.append((start + pick([0.0, 3.5]), True))
        if pick([True, True, True, False]):  # the ignition-off arrived (inside the last packet or after it)
            events.append((t - pick([0.0, 2.5, -4.0]), False))
        t += pick([30.0, 3 * GAP, 50 * GAP])
    alone = [pick([True, False]) for _ in events]
    packets: list[dict[str, Any]] = []
    for a, b in windows:
        sig = {}
        for name, rate in (("wheel_speed", 1.0), ("engine_speed", 2.0)):
            ts = a + np.arange(int((b - a) * rate)) / rate
            sig[name] = {"t": ts.tolist(), "v": np.round(rng.uniform(0, 80, ts.size), 3).tolist()}
        packets.append({"signals": sig, "ignition": []})
    for (te, on), lone in zip(events, alone, strict=True):
        host = next((p for p, (a, b) in zip(packets[: len(windows)], windows, strict=True) if a <= te < b), None)
        if lone or host is None:  # an event sent in a packet of its own
            packets.append({"signals": {}, "ignition": [{"t": te, "on": on}]})
        else:
            host["ignition"].append({"t": te, "on": on})
    for seq, p in enumerate(packets):
        p["seq"] = seq
        if not p["ignition"]:
            del p["ignition"]
    return Timeline(packets)


@st.composite
def timelines(draw: st.DrawFn) -> Timeline:
    """Timelines of 2–4 ignition cycles, every choice drawn by hypothesis (so failures shrink)."""
    return build_timeline(
        lambda options: draw(st.sampled_from(list(options))), draw(st.integers(0, 2**32 - 1)), draw(st.integers(2, 4))
    )


def oracle(packets: list[dict[str, Any]], gap: float) -> list[dict[str, Any]]:
    """The trips by the rules, sample by sample (independent of the service's span planning)."""
    rank = {"on": 0, "sample": 1, "off": 2}  # at one instant: ignition-on, then samples, then ignition-off
    points = []
    for p in packets:
        for name, c in p["signals"].items():
            points += [(t, rank["sample"], (name, t, v)) for t, v in zip(c["t"], c["v"], strict=True)]
        for ev in p.get("ignition", []):
            points.append((ev["t"], rank["on" if ev["on"] else "off"], None))
    points = sorted(set(points), key=lambda x: (x[0], x[1]))
    segments: list[list[tuple[float, int, Any]]] = [[]]
    for pt in points:
        if pt[1] == rank["on"]:
            segments.append([pt])
        elif pt[1] == rank["off"]:
            segments[-1].append(pt)
            segments.append([])
        else:
            segments[-1].append(pt)
    trips = []
    for seg in segments:
        if not seg:
            continue
        cycle = seg[0][1] == rank["on"] and seg[-1][1] == rank["off"]
        pieces: list[list[tuple[float, int, Any]]] = [[seg[0]]]
        for prev, pt in itertools.pairwise(seg):
            if not cycle and pt[0] - prev[0] > gap:
                pieces.append([])
            pieces[-1].append(pt)
        for piece in pieces:
            trips.append(
                {
                    "start_s": piece[0][0],
                    "last_sample_s": piece[-1][0],
                    "ignition_on_s": next((t for t, r, _ in piece if r == rank["on"]), None),
                    "ignition_off_s": next((t for t, r, _ in piece if r == rank["off"]), None),
                    "samples": sorted(x for _t, r, x in piece if r == rank["sample"]),
                }
            )
    return trips


def observed(client: Any, fleet: Any) -> list[dict[str, Any]]:
    """The fleet's trips through the API, with the samples each holds."""
    trips = client.get("/v1/trips?limit=1000", headers=fleet.h(fleet.manager)).json()
    out = []
    for t in trips:
        sig = client.get(f"/v1/trips/{t['id']}/samples", headers=fleet.h(fleet.manager)).json()["signals"]
        samples = sorted(
            (name, ts, v) for name, c in sig.items() if name != "ignition" for ts, v in zip(c["t"], c["v"], strict=True)
        )
        keys = ("start_s", "last_sample_s", "ignition_on_s", "ignition_off_s", "end_s", "status", "code", "n_samples")
        out.append({**{k: t[k] for k in keys}, "samples": samples, "id": t["id"]})
    return out


def send(client: Any, fleet: Any, packets: list[dict[str, Any]]) -> None:
    for p in packets:
        r = client.post(URL, json=p, headers=fleet.dev)
        assert r.status_code == 201, r.text


@pytest.fixture
def gap_client(settings: Any, engine: Any) -> Any:
    from fastapi.testclient import TestClient

    from service.app import create_app

    app = create_app(settings.model_copy(update={"trip_idle_gap_s": GAP}))
    with TestClient(app) as c:
        yield c
    app.state.engine.dispose()


def core(trips: list[dict[str, Any]]) -> list[dict[str, Any]]:
    keys = ("start_s", "last_sample_s", "ignition_on_s", "ignition_off_s", "samples")
    return [{k: t[k] for k in keys} for t in trips]


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(tl=timelines(), data=st.data())
def test_any_arrival_order_gives_the_in_order_trips(gap_client, engine, tl, data):
    order = data.draw(st.permutations(range(len(tl.packets))), label="arrival order")
    in_order = make_fleet(engine, f"In order {next(_names)}", f"IO-{next(_names)}")
    shuffled = make_fleet(engine, f"Shuffled {next(_names)}", f"SH-{next(_names)}")
    send(gap_client, in_order, tl.packets)
    send(gap_client, shuffled, [tl.packets[i] for i in order])
    expected = oracle(tl.packets, GAP)
    got_in_order = observed(gap_client, in_order)
    assert core(got_in_order) == expected
    got_shuffled = observed(gap_client, shuffled)
    for a, b in zip(got_shuffled, got_in_order, strict=True):
        assert {k: v for k, v in a.items() if k not in ("code", "id")} == {
            k: v for k, v in b.items() if k not in ("code", "id")
        }
        assert a["code"].split("-")[-1] == b["code"].split("-")[-1]  # same number within the day
    assert len(got_shuffled) == len(got_in_order)
    # every trip but the last is closed; a trip's end is its ignition-off or its last sample
    for t in got_in_order[:-1]:
        assert t["status"] == "closed" and t["end_s"] == (t["ignition_off_s"] or t["last_sample_s"])
    assert sum(t["n_samples"] for t in got_in_order) == sum(len(t["samples"]) for t in expected)


def test_issue_example_late_packets_join_the_trip_whose_span_they_fall_in(gap_client, engine):
    """The issue's case: arrival order 0, 3, 1, 2 with an ignition cycle ending at +20 s."""
    rng = np.random.default_rng(3)
    pk = []
    for k in range(4):
        a = T0 + 10 * k if k < 2 else T0 + 100 + 10 * k  # packets 2, 3 after ignition-off and a pause
        ts = a + np.arange(10.0)
        pk.append({"seq": k, "signals": {"wheel_speed": {"t": ts.tolist(), "v": rng.uniform(0, 80, 10).tolist()}}})
    pk[0]["ignition"] = [{"t": T0, "on": True}]
    pk[1]["ignition"] = [{"t": T0 + 20.0, "on": False}]
    pk[2]["ignition"] = [{"t": T0 + 120.0, "on": True}]
    fleet = make_fleet(engine, "Issue example", "IE-1")
    send(gap_client, fleet, [pk[i] for i in (0, 3, 1, 2)])
    trips = observed(gap_client, fleet)
    assert [(t["start_s"], t["ignition_off_s"]) for t in trips] == [(T0, T0 + 20.0), (T0 + 120.0, None)]
    assert trips[0]["samples"][-1][1] < T0 + 20.0  # trip 1 holds nothing after its ignition-off
    assert len(trips[1]["samples"]) == 20  # trip 2 holds packets 2 and 3


def test_late_ignition_off_merges_and_late_ignition_on_splits(gap_client, engine):
    """Samples move between trips, trips merge and split, codes renumber, closed trips are requeued."""
    from sqlalchemy import select

    from service.db import session_scope
    from service.models import Job

    rng = np.random.default_rng(4)

    def packet(seq: int, a: float, ign: list[dict[str, Any]] | None = None) -> dict[str, Any]:
        ts = a + np.arange(10.0)
        p: dict[str, Any] = {
            "seq": seq,
            "signals": {"wheel_speed": {"t": ts.tolist(), "v": rng.uniform(0, 80, 10).tolist()}},
        }
        if ign:
            p["ignition"] = ign
        return p

    fleet = make_fleet(engine, "Merge split", "MS-1")
    on = [{"t": T0, "on": True}]
    # an ignition-on, then data after a silence > the idle gap: two trips while the ignition-off is missing
    send(gap_client, fleet, [packet(0, T0, on), packet(1, T0 + 3 * GAP), packet(2, T0 + 6 * GAP)])
    assert len(observed(gap_client, fleet)) == 3
    # the late ignition-off closes the cycle: one trip from the ignition-on to it
    send(gap_client, fleet, [{"seq": 3, "ignition": [{"t": T0 + 6 * GAP + 9.5, "on": False}]}])
    trips = observed(gap_client, fleet)
    assert len(trips) == 1 and trips[0]["start_s"] == T0 and trips[0]["ignition_off_s"] == T0 + 6 * GAP + 9.5
    assert len(trips[0]["samples"]) == 30 and trips[0]["status"] == "closed"
    # a late ignition-on inside the cycle splits it: the samples after it move to a new trip, and the
    # stretch before it (no longer a cycle) splits at its silence
    send(gap_client, fleet, [{"seq": 4, "ignition": [{"t": T0 + 3 * GAP + 4.0, "on": True}]}])
    trips = observed(gap_client, fleet)
    assert [t["start_s"] for t in trips] == [T0, T0 + 3 * GAP, T0 + 3 * GAP + 4.0]
    assert [len(t["samples"]) for t in trips] == [10, 4, 16]
    assert [t["code"][-2:] for t in trips] == ["-1", "-2", "-3"]
    assert [t["status"] for t in trips] == ["closed", "closed", "closed"]
    with session_scope(engine) as s:
        queued = set(s.scalars(select(Job.dedupe_key).where(Job.kind == "pipeline", Job.status == "queued")))
    assert {f"pipeline:trip:{t['id']}" for t in trips} <= queued  # every changed closed trip is rerun


def test_two_api_processes_receiving_one_device_concurrently(db_url, engine, tmp_path):
    """Two ``haulwise serve`` processes, two client threads each, one device's packets shuffled across
    them: the trips are exactly the oracle's (the truck's ingest lock serialises the planning)."""
    import threading

    import httpx

    from tests.service.test_ingest_server import serve

    rng = np.random.default_rng(17)
    env = {"HAULWISE_TRIP_IDLE_GAP_S": str(GAP)}
    with serve(db_url, tmp_path, **env) as a, serve(db_url, tmp_path, **env) as b:
        for round_ in range(3):
            tl = build_timeline(lambda options: options[int(rng.integers(len(options)))], 100 + round_, 8)
            fleet = make_fleet(engine, f"Concurrent {round_}", f"CC-{round_}")
            order = rng.permutation(len(tl.packets))
            lanes = [[tl.packets[i] for i in order[k::4]] for k in range(4)]
            failures: list[str] = []

            def run(base: str, packets: list[dict[str, Any]], headers: dict[str, str], failures: list[str]) -> None:
                with httpx.Client(base_url=base, timeout=60) as c:
                    for p in packets:
                        r = c.post(URL, json=p, headers=headers)
                        if r.status_code != 201:
                            failures.append(f"{r.status_code} {r.text[:200]}")

            threads = [
                threading.Thread(target=run, args=(srv.base, lane, fleet.dev, failures))
                for srv, lane in zip((a, b, a, b), lanes, strict=True)
            ]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            assert failures == []
            with httpx.Client(base_url=a.base) as c:
                got = observed(c, fleet)
            assert core(got) == oracle(tl.packets, GAP), f"round {round_}"
            assert [t["code"][-2:] for t in got] == [t["code"][-2:] for t in sorted(got, key=lambda x: x["start_s"])]
        assert "Traceback" not in a.log() + b.log()
