"""The fleet's report data version (migration 0008): the database triggers that keep it, on SQLite and
PostgreSQL. Cached reports are keyed on it (``service.reports.service.fleet_period``), so every change a
report can see must raise it — whoever makes the change (here: plain ORM writes, not the services) — and
the ingest's per-packet trip updates must not."""

from __future__ import annotations

import datetime as dt

from sqlalchemy import Engine, delete, update

from service.db import session_scope
from service.models import Trip, TripResult, TripStatus
from service.reports import repository as repo
from tests.conftest import make_fleet


def _version(engine: Engine, fleet_id: int) -> int | None:
    with session_scope(engine) as s:
        return repo.report_version(s, fleet_id)


def _trip(fleet_id: int, truck_id: int, driver_id: int, start: float) -> Trip:
    return Trip(
        fleet_id=fleet_id,
        truck_id=truck_id,
        driver_id=driver_id,
        code="2025.01.01-1",
        day="2025-01-01",
        start_s=start,
        end_s=start + 600,
        first_sample_s=start,
        last_sample_s=start + 600,
        status=TripStatus.CLOSED,
        n_samples=10,
    )


def _result(trip: Trip, fuel: float) -> TripResult:
    return TripResult(
        trip_id=trip.id,
        fleet_id=trip.fleet_id,
        pipeline_version="test",
        summary={},
        steps={},
        state_a={},
        state_b={},
        n_segments=0,
        junctions=[],
        aggregates={"n_samples": 10, "fuel_used_l": fuel},
        computed_at=dt.datetime.now(dt.UTC),
    )


def test_report_version_rises_on_every_change_a_report_sees(engine: Engine) -> None:
    f = make_fleet(engine)
    other = make_fleet(engine, "Other", "OT-01")
    seen = [_version(engine, f.fleet_id)]

    def changed(what: str) -> None:
        v = _version(engine, f.fleet_id)
        assert v is not None and (seen[-1] is None or v > seen[-1]), what
        seen.append(v)

    def unchanged(what: str) -> None:
        assert _version(engine, f.fleet_id) == seen[-1], what

    with session_scope(engine) as s:
        trip = _trip(f.fleet_id, f.truck_id, f.driver_id, 1.7e9)
        s.add(trip)
        s.commit()
        tid = trip.id
    unchanged("a new trip without results")
    with session_scope(engine) as s:
        s.execute(update(Trip).where(Trip.id == tid).values(start_s=1.7e9 - 60, driver_id=other.driver_id))
        s.execute(update(Trip).where(Trip.id == tid).values(start_s=1.7e9, driver_id=f.driver_id))
        s.commit()
    unchanged("an open trip's start and driver moving before it has results")
    with session_scope(engine) as s:
        t = s.get(Trip, tid)
        assert t is not None
        s.add(_result(t, 10.0))
        s.commit()
    changed("a trip result written")
    with session_scope(engine) as s:
        s.execute(update(TripResult).where(TripResult.trip_id == tid).values(aggregates={"n_samples": 10}))
        s.commit()
    changed("a trip result rewritten (rerun)")
    with session_scope(engine) as s:
        s.execute(update(Trip).where(Trip.id == tid).values(last_sample_s=1.7e9 + 900, n_samples=20))
        s.execute(update(Trip).where(Trip.id == tid).values(driver_id=f.driver_id, start_s=1.7e9))  # same values
        s.commit()
    unchanged("ingest's per-packet trip updates, and writes of unchanged values")
    with session_scope(engine) as s:
        s.execute(update(Trip).where(Trip.id == tid).values(driver_id=other.driver_id))
        s.commit()
    changed("a re-attribution")
    with session_scope(engine) as s:
        s.execute(update(Trip).where(Trip.id == tid).values(driver_id=None))
        s.commit()
    changed("a trip made unattributed")
    with session_scope(engine) as s:
        s.execute(update(Trip).where(Trip.id == tid).values(start_s=1.7e9 + 86400))
        s.commit()
    changed("a re-segmented start")
    v_other = _version(engine, other.fleet_id)
    with session_scope(engine) as s:
        s.execute(delete(Trip).where(Trip.id == tid))  # cascades to the result
        s.commit()
    changed("a trip deleted")
    assert _version(engine, other.fleet_id) == v_other, "another fleet's version is not touched"
