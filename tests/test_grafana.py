"""Grafana dashboards (dashboards/*.json): every panel's SQL runs on a migrated PostgreSQL holding data.

The data come through the real path: an emulated trip posted by a logger client, processed by the
worker (packets, sample_blocks, trips, jobs, trip_results all filled). Grafana's macros are replaced
by the SQL Grafana itself generates for PostgreSQL, with a time range covering the data; Prometheus
panels must use metrics the service exports.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import text

ROOT = Path(__file__).resolve().parents[1]
DASHBOARDS = sorted((ROOT / "dashboards").glob("*.json"))
PG_UID = "haulwise-postgres"
FROM_ISO, TO_ISO = "2000-01-01T00:00:00Z", "2100-01-01T00:00:00Z"
FROM_S, TO_S = 946684800, 4102444800


def _interval_s(s: str) -> int:
    m = re.fullmatch(r"(\d+)([smhdw])", s.strip().strip("'\""))
    assert m, f"bad interval {s!r}"
    return int(m[1]) * {"s": 1, "m": 60, "h": 3600, "d": 86400, "w": 604800}[m[2]]


def _split_args(body: str) -> list[str]:
    depth, cur, out = 0, "", []
    for ch in body:
        if ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
            continue
        depth += ch == "("
        depth -= ch == ")"
        cur += ch
    out.append(cur.strip())
    return out


def _macro(sql: str, name: str, render: Any) -> str:
    """Replace ``$__name(args)`` (arguments may hold parentheses) with ``render(args)``."""
    key = f"$__{name}("
    while key in sql:
        i = sql.index(key)
        j, depth = i + len(key), 1
        while depth:
            depth += {"(": 1, ")": -1}.get(sql[j], 0)
            j += 1
        sql = sql[:i] + render(_split_args(sql[i + len(key) : j - 1])) + sql[j:]
    return sql


def substitute(sql: str, variables: dict[str, str]) -> str:
    """Grafana PostgreSQL macros and template variables → plain SQL (what Grafana sends the server)."""

    def group(a: list[str]) -> str:
        return f"to_timestamp(floor(extract(epoch FROM {a[0]}) / {_interval_s(a[1])}) * {_interval_s(a[1])})"

    sql = _macro(sql, "timeGroupAlias", lambda a: group(a) + ' AS "time"')
    sql = _macro(sql, "timeGroup", group)
    sql = _macro(sql, "timeFilter", lambda a: f"{a[0]} BETWEEN '{FROM_ISO}' AND '{TO_ISO}'")
    sql = _macro(sql, "unixEpochFilter", lambda a: f"{a[0]} >= {FROM_S} AND {a[0]} <= {TO_S}")
    sql = sql.replace("$__timeFrom()", f"'{FROM_ISO}'").replace("$__timeTo()", f"'{TO_ISO}'")
    for k, v in variables.items():
        sql = sql.replace("${" + k + "}", v).replace("$" + k, v)
    assert "$" not in sql, f"unsubstituted macro or variable in: {sql}"
    return sql


def panels(doc: dict[str, Any]) -> Iterator[dict[str, Any]]:
    for p in doc.get("panels", []):
        yield p
        yield from p.get("panels", [])  # collapsed rows


@pytest.fixture(scope="module")
def pg_with_data(postgres_url: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    from fastapi.testclient import TestClient

    from pipelines.emulator.fleet import FleetConfig, simulate_fleet
    from pipelines.packets import packetize
    from service.app import create_app
    from service.db import make_engine
    from service.loggerclient import LoggerClient
    from service.settings import Settings, get_settings
    from service.worker import Worker
    from tests.conftest import make_fleet, truncate_all

    engine = make_engine(postgres_url, pool_size=2)
    truncate_all(engine)
    tmp = tmp_path_factory.mktemp("grafana")
    fleet = make_fleet(engine, "Grafana Haulage")
    trip = next(
        iter(
            simulate_fleet(
                FleetConfig(
                    trucks=1,
                    days=1,
                    seed=5,
                    trips_per_day=(1, 1),
                    motorway_km=2,
                    rural_km=1,
                    urban_features=2,
                    routes=1,
                )
            )
        )
    )
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HAULWISE_DATABASE_URL", postgres_url)
        mp.setenv("HAULWISE_ARCHIVE_DIR", str(tmp / "archive"))
        mp.setenv("HAULWISE_PIPELINE_SETTLE_S", "0")
        get_settings.cache_clear()
        app = create_app(
            Settings(
                database_url=postgres_url,
                archive_dir=str(tmp / "archive"),
                log_json=False,
                rate_limit_packets_per_s=1000,
                rate_limit_burst=10000,
            )
        )
        with TestClient(app) as client:
            rep = LoggerClient("http://testserver", fleet.device_key, client=client).send_all(packetize(trip.raw, 10.0))
            assert rep.rejected == 0
        Worker(engine, poll_s=0.05).run(once=True)
        get_settings.cache_clear()
        app.state.engine.dispose()
    yield engine, fleet
    truncate_all(engine)
    engine.dispose()


def test_dashboards_exist_and_use_the_provisioned_datasources():
    import yaml

    assert {p.stem for p in DASHBOARDS} >= {"ingest-health", "fleet-overview"}
    ds = yaml.safe_load((ROOT / "deploy/grafana/provisioning/datasources/haulwise.yml").read_text())["datasources"]
    uids = {d["uid"] for d in ds}
    for path in DASHBOARDS:
        doc = json.loads(path.read_text())
        assert doc["uid"] and doc["title"] and list(panels(doc))
        ids = [p["id"] for p in panels(doc)]
        assert len(ids) == len(set(ids)), f"{path.name}: duplicate panel ids"
        for p in panels(doc):
            for t in p.get("targets", []):
                assert t["datasource"]["uid"] in uids, (path.name, p["title"])


def test_prometheus_panels_use_exported_metrics():
    from prometheus_client import REGISTRY

    import service.observability  # noqa: F401 - registers the metrics

    names = {m.name + suffix for m in REGISTRY.collect() for suffix in ("", "_total", "_bucket", "_sum", "_count")}
    for path in DASHBOARDS:
        for p in panels(json.loads(path.read_text())):
            for t in p.get("targets", []):
                for metric in re.findall(r"haulwise_\w+", t.get("expr", "")):
                    assert metric in names, f"{path.name} / {p['title']}: unknown metric {metric}"


@pytest.mark.parametrize("path", DASHBOARDS, ids=[p.stem for p in DASHBOARDS])
def test_every_panel_sql_runs_on_postgresql_with_data(pg_with_data, path):
    engine, fleet = pg_with_data
    doc = json.loads(path.read_text())
    variables = {v["name"]: str(fleet.fleet_id) for v in doc.get("templating", {}).get("list", [])}
    n_sql = 0
    with engine.connect() as conn:
        for p in panels(doc):
            for t in p.get("targets", []):
                if t["datasource"]["uid"] != PG_UID:
                    continue
                n_sql += 1
                rows = conn.execute(text(substitute(t["rawSql"], variables))).mappings().all()
                if t.get("format") == "time_series":
                    assert rows and "time" in rows[0], f"{p['title']}: a time series needs rows with a time column"
                else:
                    assert rows is not None
        for v in doc.get("templating", {}).get("list", []):
            if v.get("type") == "query":
                opts = conn.execute(text(v["query"])).mappings().all()
                assert {str(o["__value"]) for o in opts} >= {str(fleet.fleet_id)}
    assert n_sql > 0


def test_fleet_panels_agree_with_the_report_api(pg_with_data):
    """The Grafana fleet L/100 km is the same number as the API's fleet report."""
    from service.db import session_scope
    from service.deps import User
    from service.models import Role
    from service.reports import service as svc

    engine, fleet = pg_with_data
    doc = json.loads((ROOT / "dashboards/fleet-overview.json").read_text())
    panel = next(p for p in panels(doc) if p["title"] == "Fleet L/100 km")
    with engine.connect() as conn:
        l100 = conn.execute(text(substitute(panel["targets"][0]["rawSql"], {"fleet": str(fleet.fleet_id)}))).scalar()
    with session_scope(engine) as s:
        rep = svc.report(s, User(0, Role.MANAGER, fleet.fleet_id), "fleet", fleet.fleet_id, None, None)
    assert l100 == pytest.approx(rep["figures"]["l_per_100km"]["value"], rel=1e-9)


def test_substitute_handles_nested_arguments():
    sql = substitute(
        "SELECT $__timeGroupAlias(to_timestamp(t.start_s), '1d') WHERE $__unixEpochFilter(t.start_s) AND f IN ($fleet)",
        {"fleet": "7"},
    )
    assert "floor(extract(epoch FROM to_timestamp(t.start_s)) / 86400)" in sql and "f IN (7)" in sql
