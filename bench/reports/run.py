"""Report API latency on a year of derived data for 20 trucks (issue 7).

Builds (once; reused while it holds the same data) a PostgreSQL database with one year of trips and
trip results for a 20-truck fleet — 2 trips per truck and day, 14,600 trips — whose aggregates are real
pipeline aggregates of emulated trips of both styles, rescaled per trip (distance/time factor, gross mass
drawn as in the emulator). Then, against the service under uvicorn on 127.0.0.1, 10 concurrent clients
request driver reports (random driver) and the fleet ranking, for the last 30 days and for the whole
year, and the benchmark prints p50/p95 latency:

* ``cold``: the first request for a (fleet, period) with the report cache cleared (the period is read
  from the report rollup, or from the trips where the rollup does not cover it);
* ``warm``: the steady state (the period's documents are reused while the fleet's report data version is
  unchanged);
* ``trips`` baseline (unless ``--no-trips-base``): the same server and requests with
  ``HAULWISE_REPORT_ROLLUP=0`` (every trip's aggregates merged).

With ``--before-tree DIR`` (a checkout of older code, e.g. ``git archive <commit> | tar -x -C DIR``) the
older code's service is measured the same way in the same run, on a copy of the database whose rollup
that code rebuilt (``--before-db``, made once), and the ratios this code / before are printed; the load
average is printed at the start, between the runs and at the end (the machine is shared).

Targets (issue 15 item 8): cold ≤ 1 s (a year for 20 trucks) and warm p95 ≤ 100 ms, every endpoint and period.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import datetime as dt
import os
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

PG_ADMIN = os.environ.get("HAULWISE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres")
DB_NAME = "haulwise_bench_reports_rollup"
TRUCKS, DAYS, TRIPS_PER_DAY = 20, 365, 2
START = dt.datetime(2025, 1, 1, tzinfo=dt.UTC)
EXTENSIVE_SKIP = {"mass_kg", "mass_method", "tonne_km", "n_samples"}


def templates() -> dict[str, list[dict[str, Any]]]:
    """Pipeline aggregates of a few short emulated trips per style (the realistic shapes to rescale)."""
    from pipelines.emulator.fleet import FleetConfig, simulate_fleet
    from pipelines.fleet.report_aggregates import trip_aggregates
    from pipelines.flows import run_trip
    from pipelines.jsonsafe import json_clean
    from pipelines.truck import DAF_CF85

    out: dict[str, list[dict[str, Any]]] = {}
    cfg = FleetConfig(
        trucks=2, days=2, seed=21, trips_per_day=(1, 1), motorway_km=3, rural_km=2, urban_features=2, routes=2
    )
    for trip in simulate_fleet(cfg):
        res = run_trip(trip.raw, DAF_CF85, weighbridge_mass_kg=trip.truth.summary["weighbridge_mass_kg"])
        out.setdefault(trip.style, []).append(json_clean(trip_aggregates(res.frame, res.summary)))
    return out


def scaled(x: Any, f: float) -> Any:
    if isinstance(x, dict):
        return {k: (v if k in EXTENSIVE_SKIP else scaled(v, f)) for k, v in x.items()}
    if isinstance(x, list):
        return [scaled(v, f) for v in x]
    if isinstance(x, float):
        return round(x * f, 3)
    if isinstance(x, int) and not isinstance(x, bool):
        return round(x * f)
    return x


def build(db_url: str, rng: np.random.Generator) -> dict[str, Any]:
    """Fleet, 20 trucks and drivers, a manager token, and a year of trips with results."""
    from sqlalchemy import insert

    from service.admin import service as adm
    from service.db import make_engine, session_scope
    from service.models import Trip, TripResult

    tpl = templates()
    engine = make_engine(db_url)
    with session_scope(engine) as s:
        f = adm.create_fleet(s, "Bench Haulage")
        trucks, drivers = [], []
        for i in range(TRUCKS):
            t = adm.create_truck(s, f.id, f"BENCH-{i:02d}")
            d = adm.create_driver(s, f.id, f"Driver {i:02d}")
            adm.assign_driver(s, t.id, d.id, 0.0)
            trucks.append(t.id)
            drivers.append(d.id)
        token = adm.create_token(s, f.id, "manager").secret
    styles = ("aggressive", "economical")
    trips, results = [], []
    tid = 0
    now = dt.datetime.now(dt.UTC)
    for day in range(DAYS):
        d0 = START + dt.timedelta(days=day)
        for i in range(TRUCKS):
            for k in range(TRIPS_PER_DAY):
                tid += 1
                g = dict(tpl[styles[i % 2]][int(rng.integers(len(tpl[styles[i % 2]])))])
                fct = float(rng.uniform(0.6, 2.5))
                mass = float(np.clip(rng.normal(41000.0, 1700.0), 30000.0, 44000.0))
                g = scaled(g, fct)
                g["mass_kg"] = mass
                g["tonne_km"] = mass / 1000 * g["distance_m"] / 1000
                start = d0.timestamp() + 6 * 3600 + k * 5 * 3600 + float(rng.uniform(0, 1800))
                end = start + g["duration_s"]
                trips.append(
                    {
                        "id": tid,
                        "fleet_id": f.id,
                        "truck_id": trucks[i],
                        "driver_id": drivers[i],
                        "code": f"{d0:%Y.%m.%d}-{k + 1}",
                        "day": f"{d0:%Y-%m-%d}",
                        "start_s": start,
                        "end_s": end,
                        "first_sample_s": start,
                        "last_sample_s": end,
                        "status": "closed",
                        "weighbridge_mass_kg": mass,
                        "n_samples": g["n_samples"],
                        "n_packets": 0,
                    }
                )
                results.append(
                    {
                        "trip_id": tid,
                        "fleet_id": f.id,
                        "pipeline_version": "1",
                        "summary": {
                            "distance_m": g["distance_m"],
                            "fuel_used_l": g["fuel_used_l"],
                            "duration_s": g["duration_s"],
                            "mass_kg": mass,
                            "mass_method": "weighbridge",
                        },
                        "steps": {},
                        "state_a": {},
                        "state_b": {},
                        "n_segments": 0,
                        "junctions": [],
                        "aggregates": g,
                        "computed_at": now,
                    }
                )
    with engine.begin() as conn:
        for a in range(0, len(trips), 1000):
            conn.execute(insert(Trip), trips[a : a + 1000])
            conn.execute(insert(TripResult), results[a : a + 1000])
    with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as conn:
        conn.exec_driver_sql("ANALYZE")  # planner statistics, as autovacuum would gather after a bulk load
    engine.dispose()
    return {"fleet_id": f.id, "drivers": drivers, "token": token, "n_trips": len(trips)}


def prepare(rebuild: bool) -> tuple[str, dict[str, Any]]:
    from sqlalchemy import create_engine, text

    from service import migrate

    admin = create_engine(PG_ADMIN, isolation_level="AUTOCOMMIT")
    url = PG_ADMIN.rsplit("/", 1)[0] + f"/{DB_NAME}"
    with admin.connect() as c:
        exists = c.execute(text("SELECT 1 FROM pg_database WHERE datname = :n"), {"n": DB_NAME}).scalar()
        if exists and rebuild:
            c.execute(text(f'DROP DATABASE "{DB_NAME}" WITH (FORCE)'))
            exists = None
        if not exists:
            c.execute(text(f'CREATE DATABASE "{DB_NAME}"'))
    admin.dispose()
    eng = create_engine(url)
    with eng.connect() as c:
        ready = (
            exists
            and c.execute(text("SELECT to_regclass('trip_results') IS NOT NULL")).scalar()
            and c.execute(text("SELECT count(*) FROM trip_results")).scalar() == TRUCKS * DAYS * TRIPS_PER_DAY
        )
    eng.dispose()
    if not ready:
        if exists:
            return prepare(True)
        migrate.upgrade(url)
        t0 = time.perf_counter()
        info = build(url, np.random.default_rng(7))
        print(f"built {info['n_trips']} trips in {time.perf_counter() - t0:.1f} s")
    from service.admin import service as adm
    from service.db import make_engine, session_scope
    from service.models import Driver, Fleet
    from service.reports.service import rebuild_rollup

    migrate.upgrade(url)  # a database built before the rollup migration
    eng = make_engine(url)
    with session_scope(eng) as s:
        fleet_id = s.query(Fleet.id).filter(Fleet.name == "Bench Haulage").scalar()
        if rebuild or not rollup_current(s, fleet_id):
            t0 = time.perf_counter()
            n = rebuild_rollup(s, fleet_id)[fleet_id]  # the trips were inserted directly, not by the worker
            print(f"rebuilt the report rollup ({n} rows) in {time.perf_counter() - t0:.1f} s")
        else:
            print("the report rollup is current (every trip in it, rows of this code's layout): reused")
        drivers = [d for (d,) in s.query(Driver.id).filter(Driver.fleet_id == fleet_id).order_by(Driver.id)]
        token = adm.create_token(s, fleet_id, "manager", "bench").secret
    eng.dispose()
    return url, {"fleet_id": fleet_id, "drivers": drivers, "token": token}


def rollup_current(session: Any, fleet_id: int) -> bool:
    """Whether the bench fleet's rollup holds every trip, in this code's row layout (binary, with week rows)."""
    from sqlalchemy import func, select

    from service.models import ReportRollup
    from service.reports import repository as repo

    rows = select(func.count(ReportRollup.id)).where(ReportRollup.fleet_id == fleet_id)
    if session.scalar(rows.where(ReportRollup.agg_f8.is_(None))) or not session.scalar(
        rows.where(ReportRollup.span == "week")
    ):
        return False
    days = select(func.coalesce(func.sum(ReportRollup.n_rows), 0)).where(
        ReportRollup.fleet_id == fleet_id, ReportRollup.span == "day", ReportRollup.assumed.is_(False)
    )
    return int(session.scalar(days)) == repo.trip_id_stamp(session, fleet_id, None, None)[0]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_server(url: str, cache_size: int, tree: Path = ROOT) -> tuple[subprocess.Popen[bytes], str]:
    """The service of the code in ``tree`` (this checkout, or ``--before-tree``) on a free port."""
    import httpx

    port = free_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            str(tree / "bench" / "reports" / "serve.py"),
            "--db",
            url,
            "--port",
            str(port),
            "--cache-size",
            str(cache_size),
        ]
    )
    base = f"http://127.0.0.1:{port}"
    for _ in range(300):
        try:
            if httpx.get(base + "/healthz", timeout=1).status_code == 200:
                return proc, base
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    proc.kill()
    raise RuntimeError("the service did not start")


def load(base: str, token: str, paths: list[str], clients: int) -> list[float]:
    """Latencies [s] of ``paths`` requested by ``clients`` concurrent clients (each its own connection)."""
    import httpx

    chunks = [paths[i::clients] for i in range(clients)]

    def run(chunk: list[str]) -> list[float]:
        out = []
        with httpx.Client(base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=120) as c:
            for p in chunk:
                t0 = time.perf_counter()
                r = c.get(p)
                out.append(time.perf_counter() - t0)
                r.raise_for_status()
        return out

    with cf.ThreadPoolExecutor(clients) as ex:
        return [x for xs in ex.map(run, chunks) for x in xs]


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs) * 1000, q))


def clear_cache(base: str) -> None:
    import httpx

    httpx.post(base + "/_bench/clear-cache", timeout=30).raise_for_status()


def prepare_before(tree: Path, url: str, name: str) -> str:
    """The database of the ``--before-tree`` code: a copy of the bench database whose rollup the before
    code rebuilt (in its own row layout); made once and reused."""
    from sqlalchemy import create_engine, text

    admin = create_engine(PG_ADMIN, isolation_level="AUTOCOMMIT")
    before_url = PG_ADMIN.rsplit("/", 1)[0] + f"/{name}"
    with admin.connect() as c:
        exists = c.execute(text("SELECT 1 FROM pg_database WHERE datname = :n"), {"n": name}).scalar()
        if not exists:
            c.execute(text(f'CREATE DATABASE "{name}" TEMPLATE "{DB_NAME}"'))
    admin.dispose()
    if not exists:
        code = (
            f"import sys; sys.path.insert(0, {str(tree)!r}); "
            "from service.db import make_engine, session_scope; "
            "from service.reports.service import rebuild_rollup; "
            f"s = session_scope(make_engine({before_url!r})).__enter__(); print(rebuild_rollup(s))"
        )
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, cwd=str(tree))
        print(f"rebuilt the before code's rollup in {name} in {time.perf_counter() - t0:.1f} s")
    return before_url


def before_token(before_url: str, fleet_id: int) -> str:
    """A manager token of the bench fleet in the before database."""
    from service.admin import service as adm
    from service.db import make_engine, session_scope

    eng = make_engine(before_url)
    with session_scope(eng) as s:
        token = str(adm.create_token(s, fleet_id, "manager", "bench").secret)
    eng.dispose()
    return token


def measure(
    url: str,
    info: dict[str, Any],
    a: argparse.Namespace,
    rollup: bool,
    paths: Any,
    periods: Any,
    tree: Path = ROOT,
) -> Any:
    """Cold (cache cleared before each, ``a.cold`` times) and warm latencies per (period, endpoint)."""
    os.environ["HAULWISE_REPORT_ROLLUP"] = "1" if rollup else "0"
    cold: dict[tuple[str, str], list[float]] = {}
    warm: dict[tuple[str, str], list[list[float]]] = {}
    proc, base = start_server(url, 64, tree)
    try:
        load(base, info["token"], ["/v1/me"] * a.clients, a.clients)  # connections, imports
        for period in periods:
            for kind in ("report", "ranking"):
                xs = []
                for _ in range(a.cold if rollup else a.cold_base):
                    clear_cache(base)
                    xs.append(load(base, info["token"], paths(kind, period, 1), 1)[0])
                cold[(period, kind)] = xs
                # warm: the period is cached (the cold request above built it)
                warm[(period, kind)] = [
                    load(base, info["token"], paths(kind, period, a.requests), a.clients)
                    for _ in range(a.repeats if rollup else 1)
                ]
    finally:
        proc.terminate()
        proc.wait(10)
        os.environ.pop("HAULWISE_REPORT_ROLLUP", None)
    return cold, warm


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clients", type=int, default=10)
    ap.add_argument("--requests", type=int, default=200, help="warm requests per endpoint and period")
    ap.add_argument("--cold", type=int, default=5, help="cold requests per endpoint and period (rollup)")
    ap.add_argument("--cold-base", type=int, default=2, help="cold requests per endpoint and period (no rollup)")
    ap.add_argument("--rebuild", action="store_true", help="rebuild the database")
    ap.add_argument("--repeats", type=int, default=3, help="warm runs; the median of their p50/p95 is printed")
    ap.add_argument(
        "--before-tree",
        type=Path,
        help="a checkout of the code before a change (e.g. `git archive <commit> | tar -x -C DIR`): its "
        "service is measured the same way in the same run, on a copy of the database with its own rollup",
    )
    ap.add_argument("--before-db", default=DB_NAME + "_before", help="database of --before-tree (made once)")
    ap.add_argument(
        "--no-trips-base",
        action="store_true",
        help="skip the baseline without the rollup (HAULWISE_REPORT_ROLLUP=0; its cold year takes ~25 s a request)",
    )
    a = ap.parse_args()
    url, info = prepare(a.rebuild)
    before_url = prepare_before(a.before_tree.resolve(), url, a.before_db) if a.before_tree else None
    rng = np.random.default_rng(3)
    end = (START + dt.timedelta(days=DAYS)).date().isoformat()
    periods = {
        "30 days": f"from={(START + dt.timedelta(days=DAYS - 30)).date()}&to={end}",
        "year": f"from={START.date()}&to={end}",
    }

    def paths(kind: str, period: str, n: int) -> list[str]:
        if kind == "ranking":
            return [f"/v1/fleets/{info['fleet_id']}/ranking?{periods[period]}"] * n
        return [f"/v1/drivers/{int(rng.choice(info['drivers']))}/report?{periods[period]}" for _ in range(n)]

    load0 = os.getloadavg()
    print(f"fleet of {TRUCKS} trucks, {DAYS} days, {TRUCKS * DAYS * TRIPS_PER_DAY} trips; {a.clients} clients")
    print(f"load average at start (1/5/15 min): {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} on {os.cpu_count()} cpus")
    cold_r, warm_r = measure(url, info, a, True, paths, periods)
    bases: dict[str, Any] = {}
    lm = os.getloadavg()
    print(f"load average after this code's run: {lm[0]:.2f} {lm[1]:.2f} {lm[2]:.2f}")
    if before_url is not None:
        assert a.before_tree is not None
        binfo = {**info, "token": before_token(before_url, info["fleet_id"])}
        bases["before"] = measure(before_url, binfo, a, True, paths, periods, a.before_tree.resolve())
    if not a.no_trips_base:
        bases["trips"] = measure(url, info, a, False, paths, periods)
    load1 = os.getloadavg()
    head = f"{'period':8} {'endpoint':8} {'cold med':>9} {'cold max':>9} {'warm p50':>9} {'warm p95':>9}"
    for b in bases:
        head += f" {b + ' cold':>12} {b + ' p95':>11} {'cold ratio':>10} {'p95 ratio':>9}"
    print(head)
    for key, runs in warm_r.items():
        period, kind = key
        w50 = statistics.median(pct(w, 50) for w in runs)
        w95 = statistics.median(pct(w, 95) for w in runs)
        c_med, c_max = 1000 * statistics.median(cold_r[key]), 1000 * max(cold_r[key])
        line = f"{period:8} {kind:8} {c_med:9.0f} {c_max:9.0f} {w50:9.1f} {w95:9.1f}"
        for cold_b, warm_b in bases.values():
            b_cold = 1000 * statistics.median(cold_b[key])
            b95 = statistics.median(pct(w, 95) for w in warm_b[key])
            line += f" {b_cold:12.0f} {b95:11.1f} {c_med / b_cold:10.3f} {w95 / b95:9.3f}"
        ok = "ok" if c_max <= 1000 and w95 <= 100 else "MISSED"
        print(f"{line}  targets cold <= 1000 ms, warm p95 <= 100 ms: {ok}")
    print(f"load average at end (1/5/15 min): {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    print(
        f"ms; cold: first request of the period with the report cache cleared ({a.cold} times with the rollup, "
        f"{a.cold_base} without), sequential; warm: median over {a.repeats} runs of the p50/p95 of {a.requests} "
        f"requests by {a.clients} clients; target ok only if the cold max (not only the median) is <= 1000 ms; "
        + (
            f"before: the code of {a.before_tree} on its own copy of the database ({a.before_db}), measured "
            "in this run, same requests; "
            if before_url is not None
            else ""
        )
        + (
            "trips: the same server and requests with HAULWISE_REPORT_ROLLUP=0 (every trip's aggregates "
            "merged), measured in this run; "
            if not a.no_trips_base
            else ""
        )
        + "ratio = this code / baseline"
    )


if __name__ == "__main__":
    main()
