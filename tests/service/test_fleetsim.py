"""simulate-fleet --post: an emulated fleet through the admin and ingest APIs of a live server reads back
identical to the archives the emulator writes directly (issue 3 round trip)."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.archive import read_archive
from pipelines.emulator.fleet import FleetConfig, write_fleet

CFG = FleetConfig(
    trucks=2, days=1, seed=31, trips_per_day=(1, 1), motorway_km=1, rural_km=1, urban_features=1, routes=1
)


def test_posted_fleet_reads_back_identical_to_the_archives(live_url, global_admin, engine, tmp_path):
    from service.fleetsim import post_fleet

    summary = post_fleet(live_url, global_admin, CFG, fleet_name="Round trip", threads=2)
    assert summary.report.rejected == 0 and summary.report.gave_up == 0
    assert summary.report.duplicate >= 0 and len(summary.trip_ids) == summary.trips == 2
    out = write_fleet(CFG, tmp_path / "archive", "mcap")
    import json

    fleet = json.loads((out / "fleet.json").read_text())
    import httpx

    from service.admin import service as svc
    from service.db import session_scope

    with session_scope(engine) as s:
        manager = svc.create_token(s, summary.fleet_id, "manager").secret
    h = {"Authorization": f"Bearer {manager}"}
    with httpx.Client(base_url=live_url, headers=h, timeout=60) as c:
        trips = c.get("/v1/trips").json()
        trucks = {
            t["registration"]: t["id"]
            for t in c.get(
                f"/v1/admin/fleets/{summary.fleet_id}", headers={"Authorization": f"Bearer {global_admin}"}
            ).json()["trucks"]
        }
        for entry in fleet["trips"]:
            archived = read_archive(out / entry["path"])
            trip = next(t for t in trips if t["truck_id"] == trucks[entry["truck"]] and t["code"] == entry["trip_code"])
            assert trip["weighbridge_mass_kg"] == pytest.approx(archived.meta["weighbridge_mass_kg"])
            got = c.get(f"/v1/trips/{trip['id']}/samples").json()["signals"]
            assert set(got) == set(archived.signals)
            for name, series in archived.signals.items():
                assert np.array_equal(np.asarray(got[name]["t"]), series.t_s), name
                assert np.array_equal(np.asarray(got[name]["v"]), series.values), name
