"""The report rollup (issue 15 item 8) gives the same reports as the trips, and is kept so.

The emulated month of :mod:`tests.reports.emulated` (seed 11: 4 trucks, 2 economical and 2 aggressive
drivers, 120 trips run through the trip pipeline) is stored twice on SQLite and PostgreSQL: as emulated
(``load_fleet``, through the worker's ``persist_result``, which maintains the rollup), and spread over
108 days from 2025-01-01 with two trips on some days (so whole calendar months are read from month rows),
with a few trips' masses marked assumed (the include-assumed-mass variant differs); periods read month,
week and day rows and edge trips. Every driver, truck and
fleet report and the ranking (both sorts) are computed from the rollup (rows in the binary layout of
migration 0008, and once rewritten in the JSON layout before it) and from the trips
(``HAULWISE_REPORT_ROLLUP=0``) for aligned, unaligned and open periods, and compared field by field: equal
strings, keys, list lengths and statuses, numbers equal to 1e-9 relative (the rollup adds the same numbers
in another order). Nothing here was tuned: the periods are fixed before looking at any figure.
"""

from __future__ import annotations

import datetime as dt
import math
from typing import Any

import numpy as np
import pytest
from sqlalchemy import Engine, select

from service.db import session_scope
from service.deps import User
from service.models import ReportRollup, Role, Trip, TripResult, TripStatus
from service.reports import rollup
from service.reports import service as svc
from tests.reports.emulated import EmulatedTrip, LoadedFleet, emulated_fleet, load_fleet

pytestmark = [pytest.mark.isolated(group="reports-month"), pytest.mark.slow]

T0 = dt.datetime(2025, 1, 1, tzinfo=dt.UTC).timestamp()
DAY = 86400.0


def _ts(y: int, m: int, d: int, h: float = 0.0) -> float:
    return dt.datetime(y, m, d, tzinfo=dt.UTC).timestamp() + h * 3600


SPREAD_PERIODS: dict[str, tuple[float | None, float | None]] = {
    "all": (None, None),
    "february": (_ts(2025, 2, 1), _ts(2025, 3, 1)),
    "unaligned, february inside": (_ts(2025, 1, 10, 7.0), _ts(2025, 3, 20, 13.5)),
    "day-aligned, two months inside": (_ts(2025, 1, 5), _ts(2025, 4, 1)),
    "open start": (None, _ts(2025, 2, 15, 12.0)),
    "open end": (_ts(2025, 3, 3, 5.0), None),
    "one week": (_ts(2025, 1, 13), _ts(2025, 1, 20)),
    "30 days across a month end": (_ts(2025, 2, 10), _ts(2025, 3, 12)),
}
#: two whole weeks of February (read from week rows), around the rerun trip 40 and re-attributed trip 50
FEB_WEEKS = (_ts(2025, 2, 3), _ts(2025, 2, 17))


def assert_same(a: Any, b: Any, path: str = "") -> None:
    """``a == b`` with numbers to 1e-9 relative (1e-9 absolute near 0)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys {set(a) ^ set(b)}"
        for k in a:
            assert_same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list | tuple):
        assert isinstance(b, list | tuple) and len(a) == len(b), f"{path}: lengths"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and not isinstance(b, bool) and isinstance(b, int | float):
        if math.isnan(a):
            assert math.isnan(b), path
        else:
            assert b == pytest.approx(a, rel=1e-9, abs=1e-9), f"{path}: {a} != {b}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def reports(engine: Engine, fleet: LoadedFleet, period: tuple[float | None, float | None], assumed: bool) -> Any:
    svc.PERIOD_CACHE.clear()
    user = User(token_id=0, role=Role.MANAGER, fleet_id=fleet.fleet_id)
    f, t = period
    out: dict[str, Any] = {}
    with session_scope(engine) as s:
        for kind, ids in (("driver", fleet.driver_ids), ("truck", fleet.truck_ids)):
            for name, sid in sorted(ids.items()):
                out[f"{kind} {name}"] = svc.report(s, user, kind, sid, f, t, include_assumed_mass=assumed)  # type: ignore[arg-type]
        out["fleet"] = svc.report(s, user, "fleet", fleet.fleet_id, f, t, include_assumed_mass=assumed)
        for sort in ("adjusted_fuel", "score"):
            out[f"ranking {sort}"] = svc.ranking(s, user, fleet.fleet_id, f, t, assumed, sort)  # type: ignore[arg-type]
    return out


def both_ways(
    engine: Engine, fleet: LoadedFleet, period: tuple[float | None, float | None], assumed: bool, monkeypatch: Any
) -> tuple[Any, Any]:
    with session_scope(engine) as s:
        parts = rollup.period_parts(s, fleet.fleet_id, period[0], period[1], assumed)
    assert parts is not None, "the rollup must be used for a period with whole days"
    fast = reports(engine, fleet, period, assumed)
    monkeypatch.setenv("HAULWISE_REPORT_ROLLUP", "0")
    slow = reports(engine, fleet, period, assumed)
    monkeypatch.delenv("HAULWISE_REPORT_ROLLUP")
    return fast, slow


def load_spread(engine: Engine, trips: tuple[EmulatedTrip, ...]) -> LoadedFleet:
    """The emulated trips re-timed over 108 days from 2025-01-01 (trip k at day 0.9·k, 05:00 + 7 h · k mod 3)."""
    from service.admin import service as adm
    from service.results.service import persist_result

    with session_scope(engine) as s:
        f = adm.create_fleet(s, "Spread Haulage")
        trucks: dict[str, int] = {}
        drivers: dict[str, int] = {}
        styles: dict[str, str] = {}
        for tr in trips:
            tf = tr.truth
            if tf.truck not in trucks:
                trucks[tf.truck] = adm.create_truck(s, f.id, tf.truck).id
                drivers[tf.driver] = adm.create_driver(s, f.id, tf.driver).id
                adm.assign_driver(s, trucks[tf.truck], drivers[tf.driver], 0.0)
                styles[tf.driver] = tf.style
        manager = adm.create_token(s, f.id, "manager").secret
    ids = []
    for k, tr in enumerate(trips):
        tf = tr.truth
        start = T0 + math.floor(0.9 * k) * DAY + 5 * 3600 + (k % 3) * 7 * 3600
        day = dt.datetime.fromtimestamp(start, dt.UTC)
        with session_scope(engine) as s:
            trip = Trip(
                fleet_id=f.id,
                truck_id=trucks[tf.truck],
                driver_id=drivers[tf.driver],
                code=f"{day:%Y.%m.%d}-{k}",
                day=f"{day:%Y-%m-%d}",
                start_s=start,
                end_s=start + (tf.end_s - tf.start_s),
                first_sample_s=start,
                last_sample_s=start + (tf.end_s - tf.start_s),
                status=TripStatus.CLOSED,
                weighbridge_mass_kg=tf.mass_kg,
                n_samples=tr.n_samples,
            )
            s.add(trip)
            s.flush()
            persist_result(s, trip, tr.result)
            ids.append(trip.id)
    return LoadedFleet(f.id, manager, drivers, trucks, ids, styles)


def test_rollup_reports_equal_the_trip_reports_on_the_emulated_month(engine: Engine, monkeypatch: Any) -> None:
    fleet = load_fleet(engine, emulated_fleet())
    start = min(tr.truth.start_s for tr in emulated_fleet())
    d0 = dt.datetime.fromtimestamp(start, dt.UTC).replace(hour=0, minute=0, second=0).timestamp()
    for period in ((None, None), (d0 + 3 * DAY, d0 + 17 * DAY), (d0 + 2.3 * DAY, d0 + 26.6 * DAY)):
        fast, slow = both_ways(engine, fleet, period, False, monkeypatch)
        assert_same(slow, fast)
    # rows are written in the binary layout (migration 0008); rows of the JSON layout before it still read
    with session_scope(engine) as s:
        rows = list(s.scalars(select(ReportRollup).where(ReportRollup.fleet_id == fleet.fleet_id)))
        assert rows and all(r.agg_f8 is not None and "agg" not in r.data for r in rows)
        for r in rows:
            doc = rollup._part(r).to_json()
            doc["agg"] = {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in doc["agg"].items()}
            r.data, r.agg_f8 = doc, None
        s.commit()
    fast, slow = both_ways(engine, fleet, (d0 + 2.3 * DAY, d0 + 26.6 * DAY), False, monkeypatch)
    assert_same(slow, fast, "rows of the JSON layout")


def test_rollup_over_months_with_assumed_masses_reruns_reattribution_and_rebuild(
    engine: Engine, monkeypatch: Any
) -> None:
    trips = emulated_fleet()
    fleet = load_spread(engine, trips)
    with session_scope(engine) as s:
        assert s.scalar(select(ReportRollup.id).where(ReportRollup.span == "month")) is not None
        assert s.scalar(select(ReportRollup.id).where(ReportRollup.span == "week")) is not None
        # three trips' masses only assumed (as a trip without weighbridge or estimate stores them)
        for tid in fleet.trip_ids[5:8]:
            res = s.get(TripResult, tid)
            assert res is not None
            res.aggregates = {**res.aggregates, "mass_assumed": True, "mass_method": "nominal"}
        s.commit()
    with session_scope(engine) as s:
        parts = rollup.period_parts(s, fleet.fleet_id, None, None, False)
        assert parts is not None  # the ids did not change: the rollup does not see the edit ...
        assert svc.rebuild_rollup(s, fleet.fleet_id)[fleet.fleet_id] > 0  # ... so rebuild it
    for name, period in SPREAD_PERIODS.items():
        for assumed in (False, True):
            fast, slow = both_ways(engine, fleet, period, assumed, monkeypatch)
            assert_same(slow, fast, f"{name} assumed={assumed}")
    feb = SPREAD_PERIODS["february"]
    # a rerun (the worker persists trip 40 again, with another trip's result) refreshes its day and month
    from service.results.service import persist_result

    with session_scope(engine) as s:
        trip = s.get(Trip, fleet.trip_ids[40])
        assert trip is not None and feb[0] is not None and feb[1] is not None and feb[0] <= trip.start_s < feb[1]
        persist_result(s, trip, trips[41].result)
        s.commit()
    for period in (feb, FEB_WEEKS):
        fast, slow = both_ways(engine, fleet, period, False, monkeypatch)
        assert_same(slow, fast, "after a rerun")
    # re-attribution: the trips of trip 50's truck from trip 50 on go to another driver
    from service.admin import service as adm

    truck = fleet.truck_ids[trips[50].truth.truck]
    driver = next(d for n, d in sorted(fleet.driver_ids.items()) if n != trips[50].truth.driver)
    with session_scope(engine) as s:
        t50 = s.get(Trip, fleet.trip_ids[50])
        assert t50 is not None
        assert adm.assign_driver(s, truck, driver, t50.start_s).trips_updated > 0
    for period in (feb, FEB_WEEKS, (None, None)):
        fast, slow = both_ways(engine, fleet, period, False, monkeypatch)
        assert_same(slow, fast, "after a re-attribution")
    # a trip deleted without a refresh: the fingerprints differ, the report reads the trips (still right)
    with session_scope(engine) as s:
        s.delete(s.get(Trip, fleet.trip_ids[45]))
        s.commit()
    with session_scope(engine) as s:
        assert rollup.period_parts(s, fleet.fleet_id, *feb, False) is None
        svc.rebuild_rollup(s, fleet.fleet_id)
    fast, slow = both_ways(engine, fleet, feb, False, monkeypatch)
    assert_same(slow, fast, "after a delete and rebuild")


def test_rebuild_rollup_command(engine: Engine, env_settings: Any, capsys: Any) -> None:
    from service.cli import main

    trips = emulated_fleet()[:12]
    fleet = load_fleet(engine, trips)
    with session_scope(engine) as s:
        n_before = len(list(s.scalars(select(ReportRollup.id).where(ReportRollup.fleet_id == fleet.fleet_id))))
    assert n_before > 0
    assert main(["reports", "rebuild-rollup", "--fleet", str(fleet.fleet_id)]) == 0
    assert f"fleet {fleet.fleet_id}: {n_before} rollup rows" in capsys.readouterr().out
    assert main(["reports", "rebuild-rollup", "--fleet", "999999"]) == 2


LA = "America/Los_Angeles"  # UTC−8, UTC−7 from 2025-03-09 (a 23-hour day inside the spread)


def _local(y: int, m: int, d: int, h: float = 0.0) -> float:
    from zoneinfo import ZoneInfo

    return dt.datetime(y, m, d, tzinfo=ZoneInfo(LA)).timestamp() + h * 3600


def test_rollup_days_and_weeks_are_the_fleets_local_ones(engine: Engine, monkeypatch: Any) -> None:
    """Issue 15 item 4: a fleet in Los Angeles reads its report days, weeks and months in its local time. Setting
    the zone rebuilds the rollup on local days (the trips at 05:00 UTC start at 21:00 or 22:00 the day before
    there); reports of local months, a local week across the daylight-saving change and an
    unaligned period are read from it and equal the trips' reports, whose weekly rows are local Mondays."""
    from pipelines.fleet import report_rollup as rr
    from service.admin import service as adm

    trips = emulated_fleet()
    fleet = load_spread(engine, trips)
    with session_scope(engine) as s:
        adm.set_fleet_time_zone(s, fleet.fleet_id, LA)
    with session_scope(engine) as s:
        starts = [t.start_s for t in s.scalars(select(Trip).where(Trip.fleet_id == fleet.fleet_id))]
        days = set(
            s.scalars(
                select(ReportRollup.day).where(ReportRollup.fleet_id == fleet.fleet_id, ReportRollup.span == "day")
            )
        )
    assert days == {rr.day_of(t, LA) for t in starts} != {rr.day_of(t) for t in starts}

    periods = {
        "local february": (_local(2025, 2, 1), _local(2025, 3, 1)),
        "local march (23-hour day inside)": (_local(2025, 3, 1), _local(2025, 4, 1)),
        "local week across the change": (_local(2025, 3, 3), _local(2025, 3, 10)),
        "unaligned": (_local(2025, 1, 10, 7.0), _local(2025, 3, 20, 13.5)),
    }
    for name, (f, t) in periods.items():
        with session_scope(engine) as s:
            assert rollup.period_parts(s, fleet.fleet_id, f, t, False, LA) is not None, name
        fast, slow = both_ways_tz(engine, fleet, (f, t), monkeypatch)
        assert_same(slow, fast, name)
        weeks = {w["week"] for w in fast["fleet"]["weekly"]}
        assert weeks == {rr.week_of(x, LA) for x in starts if f <= x < t}, name
        assert all(dt.date.fromisoformat(w).weekday() == 0 for w in weeks)


def both_ways_tz(engine: Engine, fleet: LoadedFleet, period: tuple[float, float], monkeypatch: Any) -> tuple[Any, Any]:
    fast = reports(engine, fleet, period, False)
    monkeypatch.setenv("HAULWISE_REPORT_ROLLUP", "0")
    slow = reports(engine, fleet, period, False)
    monkeypatch.delenv("HAULWISE_REPORT_ROLLUP")
    return fast, slow
