"""End to end, as the production stack runs: 2 API processes behind a round-robin proxy, 2 workers, PostgreSQL.

An emulated fleet-day (``pipelines.emulator.fleet.FleetConfig``, short routes) is registered and posted
through the API exactly as loggers would (``service.fleetsim.post_fleet``: 10 s packets over a flaky link
with retries); the workers close the trips, run the trip pipeline, archive each trip, and the reports
are served: every trip reaches ``GET /v1/trips/{id}/results`` status ``done`` and the fleet and driver
reports have data. No process logs a credential.
"""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import pytest

from pipelines.emulator.fleet import FleetConfig
from service.admin import service as svc
from service.db import make_engine, session_scope
from service.fleetsim import post_fleet
from tests.e2e.procs import api_proc, free_port, fresh_database, running, service_env, worker_proc
from tests.e2e.proxy import RoundRobinProxy

pytestmark = [pytest.mark.postgres, pytest.mark.slow]

CONFIG = FleetConfig(
    trucks=2, days=1, seed=3, motorway_km=3.0, rural_km=2.0, urban_features=2, trips_per_day=(2, 2), routes=2
)


def wait_for(predicate, timeout_s: float, what: str, poll_s: float = 1.0):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


def test_fleet_day_from_ingest_to_reports(tmp_path: Path) -> None:
    with fresh_database() as url:
        engine = make_engine(url, pool_size=1)
        with session_scope(engine) as s:
            root = svc.create_token(s, None, "admin", "e2e root").secret
        engine.dispose()
        env = service_env(url, tmp_path / "archive", HAULWISE_PIPELINE_SETTLE_S="2", HAULWISE_TRIP_IDLE_GAP_S="600")
        apis = [api_proc(f"api{i}", env, tmp_path) for i in range(2)]
        workers = [worker_proc(f"worker{i}", env, tmp_path) for i in range(2)]
        proxy = RoundRobinProxy([("127.0.0.1", a.port) for a in apis], free_port())
        with running(*apis, *workers):
            proxy.start()
            base = f"http://127.0.0.1:{proxy.port}"
            try:
                summary = post_fleet(base, root, CONFIG, fleet_name="E2E fleet")
                out = summary.as_dict()
                print(f"\nE2E ingest: {out}; connections per API process: {dict(proxy.connections)}")
                assert summary.report.rejected == 0 and summary.report.gave_up == 0
                assert summary.trips == len(summary.trip_ids) >= 2 * CONFIG.trucks
                assert all(proxy.connections[i] > 0 for i in range(len(apis))), "load did not reach every API"
                with httpx.Client(base_url=base, headers={"Authorization": f"Bearer {root}"}, timeout=60) as http:

                    def all_done() -> list[dict] | None:
                        res = [http.get(f"/v1/trips/{t}/results").json() for t in sorted(summary.trip_ids)]
                        failed = [r for r in res if r.get("job_status") == "failed"]
                        assert not failed, failed
                        return res if all(r["status"] == "done" for r in res) else None

                    results = wait_for(all_done, 420, "every trip's pipeline results")
                    trips = http.get("/v1/trips", params={"limit": 1000}).json()
                    mine = [t for t in trips if t["fleet_id"] == summary.fleet_id]
                    assert {t["id"] for t in mine} == summary.trip_ids
                    assert all(t["status"] == "closed" for t in mine)
                    assert all(r["summary"]["distance_m"] > 1000 for r in results)
                    fleet_report = http.get(f"/v1/fleets/{summary.fleet_id}/report").json()
                    assert fleet_report["has_data"] is True
                    drivers = {t["driver_id"] for t in mine}
                    assert len(drivers) == CONFIG.trucks
                    for d in drivers:
                        rep = http.get(f"/v1/drivers/{d}/report")
                        assert rep.status_code == 200 and rep.json()["has_data"] is True, rep.text[:300]
                    ranking = http.get(f"/v1/fleets/{summary.fleet_id}/ranking")
                    assert ranking.status_code == 200, ranking.text[:300]
                archives = sorted((tmp_path / "archive").rglob("*.mcap"))
                assert len(archives) == len(summary.trip_ids)
                print(
                    f"E2E results: {len(results)} trips done, {len(archives)} archives, "
                    f"{len(drivers)} driver reports with data, fleet report has_data={fleet_report['has_data']}"
                )
            finally:
                proxy.stop()
        # no credential in any process log
        logs = "".join(p.log_path.read_text() for p in (*apis, *workers))
        assert logs, "the processes wrote no log at all"
        assert root.split("_", 2)[2] not in logs
