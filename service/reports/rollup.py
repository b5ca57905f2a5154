"""The per-driver-per-day report rollup (issue 15 item 8): maintained as trips finish, read by reports.

Rows (:class:`service.models.ReportRollup`) hold :class:`pipelines.fleet.report_rollup.Part` documents per
(day, driver, truck, assumed-mass variant), and per ISO week (Monday to Sunday, ``day`` = the Monday)
and per month the sums of their day rows. A report period is read as: the month rows of the months wholly
inside it, the week rows of the weeks wholly inside the rest, the day rows of its other whole days, and
the trips of its partial first and last days (a 30-day period: ≈ 10 rows per driver instead of 30).
Before rows are used their trip count and id fingerprints are checked against the trips of those days;
on any difference (a rollup not yet built, a trip re-attributed or deleted without a refresh) the report
falls back to the trips, so a stale rollup can make a report slower, never different.
``HAULWISE_REPORT_ROLLUP=0`` turns the rollup path off.

Days, weeks and months are those of the fleet's time zone (``fleets.time_zone``, else the setting
``trip_timezone``): a day row holds the trips that start between two local midnights, so a report of a local
month reads whole rows. Changing the fleet's time zone rebuilds its rollup (:func:`rebuild`); rows of another
zone would fail the fingerprint check and only make reports slower.
"""

from __future__ import annotations

import datetime as dt
import os
from collections.abc import Iterable, Sequence
from zoneinfo import ZoneInfo

from sqlalchemy.orm import Session

from pipelines.fleet import report_rollup as rr
from service.models import ReportRollup
from service.reports import repository as repo

VARIANTS = (False, True)


def enabled() -> bool:
    return os.environ.get("HAULWISE_REPORT_ROLLUP", "1") not in ("0", "false", "no", "off")


def _date(s: str) -> dt.date:
    return dt.date.fromisoformat(s)


def fleet_zone(session: Session, fleet_id: int) -> str:
    """The fleet's IANA time zone (the setting ``trip_timezone`` when it has none)."""
    from service.admin import repository as admin_repo
    from service.settings import get_settings

    return admin_repo.fleet_time_zone(session, fleet_id, get_settings().trip_timezone)


def _ts(d: dt.date, tz: str) -> float:
    """Epoch of local midnight starting ``d`` in ``tz``."""
    return dt.datetime(d.year, d.month, d.day, tzinfo=ZoneInfo(tz)).timestamp()


def _month(d: dt.date) -> dt.date:
    return d.replace(day=1)


def _next_month(d: dt.date) -> dt.date:
    return (d.replace(day=28) + dt.timedelta(days=4)).replace(day=1)


def _monday(d: dt.date) -> dt.date:
    return d - dt.timedelta(days=d.weekday())


def _zone_keys(a: dt.date, b: dt.date) -> tuple[list[str], list[str]]:
    """The whole ISO weeks (Mondays) inside the days ``[a, b)`` and the other days of it."""
    weeks: list[str] = []
    days: list[str] = []
    d = a
    while d < b:
        if d.weekday() == 0 and d + dt.timedelta(days=7) <= b:
            weeks.append(d.isoformat())
            d += dt.timedelta(days=7)
        else:
            days.append(d.isoformat())
            d += dt.timedelta(days=1)
    return weeks, days


def _rows_of(
    parts: dict[tuple[int | None, int], rr.Part], fleet_id: int, span: str, day: str, assumed: bool
) -> list[ReportRollup]:
    month = _month(_date(day)).isoformat()
    rows = []
    for p in parts.values():
        data, values = p.encode()
        rows.append(
            ReportRollup(
                fleet_id=fleet_id,
                span=span,
                day=day,
                month=month,
                driver_id=p.driver_id,
                truck_id=p.truck_id,
                assumed=assumed,
                n_rows=p.n_rows,
                id_sum=p.id_sum,
                drv_sum=p.drv_sum,
                data=data,
                agg_f8=values,
            )
        )
    return rows


def _by_key(parts: Sequence[rr.Part]) -> dict[tuple[int | None, int], rr.Part]:
    groups: dict[tuple[int | None, int], list[int]] = {}
    for i, p in enumerate(parts):
        groups.setdefault((p.driver_id, p.truck_id), []).append(i)
    return rr.combine(parts, groups)


def _part(row: ReportRollup) -> rr.Part:
    return rr.Part.from_json(row.driver_id, row.truck_id, row.data, row.n_rows, row.id_sum, row.drv_sum, row.agg_f8)


def _trip_parts(rows: Iterable[repo.TripAggregateRow], assumed: bool, tz: str) -> list[rr.Part]:
    return [rr.trip_part(r.trip_id, r.driver_id, r.truck_id, r.start_s, r.aggregates, assumed, tz) for r in rows]


def _refresh_month(session: Session, fleet_id: int, month: str, driver_id: int | None) -> None:
    repo.delete_rollups(session, fleet_id, "month", month, (driver_id,))
    days = repo.day_rollups_of_month(session, fleet_id, month, driver_id)
    for assumed in VARIANTS:
        parts = [_part(r) for r in days if r.assumed == assumed]
        if parts:
            repo.add_rollups(session, _rows_of(_by_key(parts), fleet_id, "month", month, assumed))


def _refresh_week(session: Session, fleet_id: int, week: str, driver_id: int | None) -> None:
    repo.delete_rollups(session, fleet_id, "week", week, (driver_id,))
    end = (_date(week) + dt.timedelta(days=7)).isoformat()
    days = repo.day_rollups_between(session, fleet_id, week, end, driver_id)
    for assumed in VARIANTS:
        parts = [_part(r) for r in days if r.assumed == assumed]
        if parts:
            repo.add_rollups(session, _rows_of(_by_key(parts), fleet_id, "week", week, assumed))


def refresh(session: Session, fleet_id: int, starts: Iterable[tuple[float, int | None]]) -> None:
    """Recompute the rollup rows of the days (in the fleet's time zone) of the given (trip start [s],
    driver) pairs and of their weeks and months, in the caller's transaction (from the trips' stored
    aggregates)."""
    tz = fleet_zone(session, fleet_id)
    driver_days = {(rr.day_of(t, tz), d) for t, d in starts}
    months: set[tuple[str, int | None]] = set()
    weeks: set[tuple[str, int | None]] = set()
    session.flush()
    for day, driver_id in sorted(driver_days, key=lambda x: (x[0], x[1] or 0)):
        d0 = _ts(_date(day), tz)
        d1 = _ts(_date(day) + dt.timedelta(days=1), tz)  # 23 or 25 h on a daylight-saving change
        repo.delete_rollups(session, fleet_id, "day", day, (driver_id,))
        trips = repo.driver_rows(session, fleet_id, driver_id, d0, d1)
        for assumed in VARIANTS:
            parts = _trip_parts(trips, assumed, tz)
            if parts:
                repo.add_rollups(session, _rows_of(_by_key(parts), fleet_id, "day", day, assumed))
        months.add((_month(_date(day)).isoformat(), driver_id))
        weeks.add((_monday(_date(day)).isoformat(), driver_id))
    for week, driver_id in sorted(weeks, key=lambda x: (x[0], x[1] or 0)):
        _refresh_week(session, fleet_id, week, driver_id)
    for month, driver_id in sorted(months, key=lambda x: (x[0], x[1] or 0)):
        _refresh_month(session, fleet_id, month, driver_id)


def refresh_trip(session: Session, fleet_id: int, start_s: float, driver_ids: Iterable[int | None]) -> None:
    """Recompute the day of a trip that was processed, rerun, re-attributed or deleted (for each of the
    drivers it had)."""
    refresh(session, fleet_id, [(start_s, d) for d in set(driver_ids)])


def rebuild(session: Session, fleet_id: int | None = None) -> dict[int, int]:
    """Rebuild the rollup of one fleet (every fleet when ``None``) from the trips, month by month (of the
    fleet's time zone), in the caller's transaction. Returns fleet id → rows written."""
    out: dict[int, int] = {}
    for fid in [fleet_id] if fleet_id is not None else repo.fleet_ids(session):
        tz = fleet_zone(session, fid)
        repo.delete_rollups(session, fid)
        n = 0
        lo, hi = repo.trip_start_range(session, fid)
        if lo is None or hi is None:
            out[fid] = 0
            continue
        m = _month(rr.local_date(lo, tz))
        while _ts(m, tz) <= hi:
            nxt = _next_month(m)
            trips = repo.period_rows(session, fid, _ts(m, tz), _ts(nxt, tz))
            for assumed in VARIANTS:
                by_day: dict[str, list[rr.Part]] = {}
                for p, r in zip(_trip_parts(trips, assumed, tz), trips, strict=True):
                    by_day.setdefault(rr.day_of(r.start_s, tz), []).append(p)
                day_parts: list[rr.Part] = []
                rows: list[ReportRollup] = []
                for day, parts in sorted(by_day.items()):
                    merged = _by_key(parts)
                    day_parts.extend(merged.values())
                    rows += _rows_of(merged, fid, "day", day, assumed)
                if day_parts:
                    rows += _rows_of(_by_key(day_parts), fid, "month", m.isoformat(), assumed)
                repo.add_rollups(session, rows)
                n += len(rows)
            session.expunge_all()
            m = nxt
        # week rows: the sums of the day rows of each ISO week (weeks cross months), read back per week
        week = _monday(_month(rr.local_date(lo, tz)))
        while _ts(week, tz) <= hi:
            end = week + dt.timedelta(days=7)
            days = repo.day_rollups_between(session, fid, week.isoformat(), end.isoformat(), None, every_driver=True)
            for assumed in VARIANTS:
                parts = [_part(r) for r in days if r.assumed == assumed]
                if parts:
                    rows = _rows_of(_by_key(parts), fid, "week", week.isoformat(), assumed)
                    repo.add_rollups(session, rows)
                    n += len(rows)
            session.expunge_all()
            week = end
        out[fid] = n
    return out


def period_parts(
    session: Session,
    fleet_id: int,
    from_s: float | None,
    to_s: float | None,
    include_assumed_mass: bool,
    tz: str = "UTC",
) -> list[rr.Part] | None:
    """The report parts of a period from the rollup (whole days of the fleet's time zone ``tz``) and the trips
    (partial days); ``None`` when the rollup is off or its rows do not match the trips of those days (the
    caller reads the trips)."""
    if not enabled():
        return None
    lo = None if from_s is None else rr.local_date(from_s, tz)
    if lo is not None and from_s is not None and _ts(lo, tz) < from_s:
        lo += dt.timedelta(days=1)  # first whole day
    hi = None if to_s is None else rr.local_date(to_s, tz)  # whole days end before hi
    if lo is not None and hi is not None and lo >= hi:
        return None  # no whole day: the trips are few
    lo_s, hi_s = (None if lo is None else _ts(lo, tz)), (None if hi is None else _ts(hi, tz))
    m_lo = None if lo is None else (lo if lo.day == 1 else _next_month(lo))
    m_hi = None if hi is None else _month(hi)
    has_months = m_lo is None or m_hi is None or m_lo < m_hi
    zones: list[tuple[dt.date, dt.date]] = []  # the whole days outside whole months: weeks and days
    if not has_months:
        assert lo is not None and hi is not None
        zones.append((lo, hi))
    else:
        if lo is not None and m_lo is not None and lo < m_lo:
            zones.append((lo, m_lo))
        if hi is not None and m_hi is not None and m_hi < hi:
            zones.append((m_hi, hi))
    weeks: list[str] = []
    days: list[str] = []
    for a, b in zones:
        w, d = _zone_keys(a, b)
        weeks += w
        days += d
    rows = repo.rollup_rows(
        session,
        fleet_id,
        include_assumed_mass,
        (None if m_lo is None else m_lo.isoformat(), None if m_hi is None else m_hi.isoformat())
        if has_months
        else None,
        weeks,
        days,
    )
    stamp = (sum(r.n_rows for r in rows), sum(int(r.id_sum) for r in rows), sum(int(r.drv_sum) for r in rows))
    if stamp != repo.trip_id_stamp(session, fleet_id, lo_s, hi_s):
        return None
    parts = [_part(r) for r in rows]
    edges: list[repo.TripAggregateRow] = []
    if from_s is not None and lo_s is not None and from_s < lo_s:
        edges += repo.period_rows(session, fleet_id, from_s, lo_s)
    if to_s is not None and hi_s is not None and hi_s < to_s:
        edges += repo.period_rows(session, fleet_id, hi_s, to_s)
    return parts + _trip_parts(edges, include_assumed_mass, tz)
