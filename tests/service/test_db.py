"""service/db.py: read sessions (autocommit on PostgreSQL, refuse writes), the idle-connection ping, and
what a warm report costs in statements (issue 15 item 8: warm p95 ≤ 100 ms; `bench/reports` measures it)."""

from __future__ import annotations

import time
from typing import Any

import pytest
from sqlalchemy import Engine, event, select, text, update

from service import db
from service.db import is_sqlite, read_session_factory
from service.models import Fleet


def test_a_read_session_refuses_writes_and_writes_nothing(engine: Engine, fleet: Any) -> None:
    sessions = read_session_factory(engine)
    with sessions() as s:
        s.add(Fleet(name="written by a read"))
        with pytest.raises(RuntimeError, match="must not write"):
            s.flush()
        s.rollback()
        with pytest.raises(RuntimeError, match="must not write"):
            s.execute(update(Fleet).where(Fleet.id == fleet.fleet_id).values(name="renamed by a read"))
    with engine.connect() as c:
        names = c.execute(select(Fleet.name)).scalars().all()
    assert names == ["Acme Haulage"]


def test_read_sessions_hold_no_transaction_on_postgresql(engine: Engine, fleet: Any) -> None:
    """On PostgreSQL a read session's statements run outside a transaction (no BEGIN/ROLLBACK round trips);
    on SQLite it is a deferred transaction (one WAL snapshot for the request)."""
    with read_session_factory(engine)() as s:
        assert s.execute(select(Fleet.id)).scalar() == fleet.fleet_id
        dbapi = s.connection().connection.dbapi_connection
        if is_sqlite(str(engine.url)):
            assert db.holds_transaction(s)
        else:
            from psycopg.pq import TransactionStatus

            assert dbapi.info.transaction_status == TransactionStatus.IDLE
            assert not db.holds_transaction(s)


def test_an_idle_pooled_connection_is_pinged_and_a_dead_one_replaced(postgres_url: str, monkeypatch) -> None:
    """PostgreSQL (a SQLite file has no server connection to lose): the pool pings a connection idle longer
    than PING_IDLE_S; one the server dropped meanwhile is replaced without an error reaching the caller."""
    monkeypatch.setattr(db, "PING_IDLE_S", 0.05)
    eng = db.make_engine(postgres_url, pool_size=1)
    admin = db.make_engine(postgres_url, pool_size=1)
    try:
        with eng.connect() as c:
            pid = c.execute(text("SELECT pg_backend_pid()")).scalar()
        with admin.connect().execution_options(isolation_level="AUTOCOMMIT") as a:
            assert a.execute(text("SELECT pg_terminate_backend(:p)"), {"p": pid}).scalar() is True
        time.sleep(0.1)
        with eng.connect() as c:  # pinged at checkout: dead, replaced by a fresh connection
            assert c.execute(text("SELECT pg_backend_pid()")).scalar() != pid
    finally:
        eng.dispose()
        admin.dispose()


def test_a_warm_report_costs_two_statements(client: Any, fleet: Any, monkeypatch) -> None:
    """A repeated report with a naive period (the fleet's local dates) reads the token and the report stamps
    (with the fleet's time zone and the subject's name) — two statements, the period itself from the cache.
    On PostgreSQL neither is inside a transaction, and the token is read on the event loop (async pool)."""
    from service.admin import repository as admin_repo

    h = fleet.h(fleet.manager)
    paths = [
        f"/v1/drivers/{fleet.driver_id}/report?from=2025-01-01&to=2025-02-01",
        f"/v1/fleets/{fleet.fleet_id}/report?from=2025-01-01&to=2025-02-01",
        f"/v1/fleets/{fleet.fleet_id}/ranking?from=2025-01-01&to=2025-02-01",
    ]
    for p in paths:
        assert client.get(p, headers=h).status_code == 200  # cold: builds the period
    seen: list[tuple[str, Any]] = []
    eng = client.app.state.engine
    pg = not is_sqlite(str(eng.url))
    real = admin_repo.token_by_prefix_pg

    async def spy(aconn: Any, prefix: str) -> Any:
        seen.append(("token (async pool)", aconn.info.transaction_status))
        return await real(aconn, prefix)

    monkeypatch.setattr(admin_repo, "token_by_prefix_pg", spy)

    def count(conn: Any, _cursor: Any, statement: str, *_a: Any) -> None:
        if statement == "BEGIN":  # SQLite's deferred read transaction (service.db); none on PostgreSQL
            assert not pg
            return
        info = getattr(conn.connection.dbapi_connection, "info", None)
        seen.append((statement, getattr(info, "transaction_status", None)))

    event.listen(eng, "after_cursor_execute", count)
    try:
        for p in paths:
            seen.clear()
            r = client.get(p, headers=h)
            assert r.status_code == 200 and r.json()["period"]["from"].startswith("2025-01-01")
            assert len(seen) == 2, [s for s, _ in seen]
            token, stamps = seen[0][0], seen[1][0]
            assert token == "token (async pool)" if pg else "api_tokens" in token
            assert "report_versions" in stamps and "time_zone" in stamps
            if pg:
                from psycopg.pq import TransactionStatus

                assert all(st == TransactionStatus.IDLE for _, st in seen)
    finally:
        event.remove(eng, "after_cursor_execute", count)
