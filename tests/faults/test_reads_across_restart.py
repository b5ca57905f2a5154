"""Read requests across a PostgreSQL restart (issue 15 item 8's warm path, service/db.py and service/deps.py).

A warm report reads its token through the async psycopg pool and its stamps through SQLAlchemy's pool,
neither pinging a connection on every request any more. After a restart of the test's own cluster every
pooled connection is dead: the next report must still answer 200 — the idle SQLAlchemy connection is
pinged at checkout (idle > PING_IDLE_S) and replaced, the token lookup retries once on a new connection —
and nothing of the fleet is lost.
"""

from __future__ import annotations

import time

import pytest
from fastapi.testclient import TestClient

from tests.conftest import make_fleet
from tests.e2e.pgcluster import PrivateCluster
from tests.e2e.procs import fresh_database, restart_postgres


@pytest.mark.timeout(300)
def test_reports_answer_right_after_a_database_restart(private_pg: PrivateCluster, tmp_path) -> None:
    from service import db
    from service.app import create_app
    from service.settings import Settings

    with fresh_database(private_pg.admin_url) as url:
        engine = db.make_engine(url)
        fleet = make_fleet(engine)
        engine.dispose()
        app = create_app(Settings(database_url=url, log_json=False, archive_dir=str(tmp_path / "archive")))
        h = fleet.h(fleet.manager)
        paths = [
            f"/v1/drivers/{fleet.driver_id}/report?from=2025-01-01&to=2025-02-01",
            f"/v1/fleets/{fleet.fleet_id}/ranking?from=2025-01-01&to=2025-02-01",
            "/v1/me",
        ]
        with TestClient(app) as client:
            for p in paths * 3:  # pooled connections in both pools
                assert client.get(p, headers=h).status_code == 200
            took_s = restart_postgres(private_pg)
            time.sleep(max(0.0, db.PING_IDLE_S + 0.2 - took_s))  # the pooled connections idle past the ping age
            after = [client.get(p, headers=h) for p in paths]
            assert [r.status_code for r in after] == [200, 200, 200], [r.text[:200] for r in after]
            assert after[2].json()["fleet_id"] == fleet.fleet_id
        app.state.engine.dispose()
