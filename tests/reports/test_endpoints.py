"""Report API: scoping (404 for another fleet), bad input (422 naming the parameter), empty periods, CSV,
every chart as PNG and SVG, OpenAPI documentation, cache invalidation, consistency with trip results."""

from __future__ import annotations

import csv
import io
import xml.etree.ElementTree as ET

import pytest

from service.reports.charts import ChartName
from tests.conftest import make_fleet
from tests.reports.emulated import emulated_fleet, load_fleet

pytestmark = pytest.mark.isolated(group="reports-month")  # the emulated month, with test_acceptance


@pytest.fixture(scope="module")
def trips():
    return emulated_fleet()


@pytest.fixture
def loaded(engine, trips):
    return load_fleet(engine, trips[:8])


def _h(tok: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {tok}"}


def test_other_fleet_and_unknown_subjects_are_404(client, engine, loaded):
    other = make_fleet(engine, "Other Fleet", "OT-01")
    did = next(iter(loaded.driver_ids.values()))
    tid = next(iter(loaded.truck_ids.values()))
    for url in (
        f"/v1/drivers/{did}/report",
        f"/v1/trucks/{tid}/report",
        f"/v1/fleets/{loaded.fleet_id}/report",
        f"/v1/fleets/{loaded.fleet_id}/ranking",
        f"/v1/drivers/{did}/charts/speed_pdf.png",
    ):
        r = client.get(url, headers=other.h(other.manager))
        assert r.status_code == 404, url
        assert r.json()["error"] == "not_found"
    assert client.get("/v1/drivers/987654/report", headers=_h(loaded.manager)).status_code == 404
    assert client.get(f"/v1/drivers/{did}/report").status_code == 401
    # compare_to another fleet's driver is 404 too
    r = client.get(f"/v1/drivers/{did}/report", params={"compare_to": other.driver_id}, headers=_h(loaded.manager))
    assert r.status_code == 404
    # analysts and admins of the fleet may read it
    assert client.get(f"/v1/drivers/{other.driver_id}/report", headers=other.h(other.analyst)).status_code == 200


@pytest.mark.parametrize(
    ("params", "name"),
    [
        ({"from": "yesterday"}, "from"),
        ({"to": "13/12/2026"}, "to"),
        ({"format": "xml"}, "format"),
        ({"compare_to": "x"}, "compare_to"),
        ({"from": "2016-09-10", "to": "2016-09-01"}, "to"),
    ],
)
def test_malformed_query_parameters_are_422_naming_the_parameter(client, fleet, params, name):
    r = client.get(f"/v1/drivers/{fleet.driver_id}/report", params=params, headers=fleet.h(fleet.manager))
    assert r.status_code == 422
    body = r.json()
    assert f"'{name}'" in body["message"]
    assert any(d.get("parameter") == name for d in body["details"])


def test_empty_period_is_a_valid_report_saying_no_data(client, loaded):
    did = next(iter(loaded.driver_ids.values()))
    r = client.get(
        f"/v1/drivers/{did}/report", params={"from": "2030-01-01", "to": "2030-02-01"}, headers=_h(loaded.manager)
    )
    assert r.status_code == 200
    doc = r.json()
    assert doc["has_data"] is False and "no processed trips" in doc["message"]
    assert doc["figures"]["n_trips"] == 0 and doc["findings"] == []
    assert doc["figures"]["fuel_used_l"]["value"] is None and doc["figures"]["fuel_used_l"]["status"] == "missing"
    rank = client.get(
        f"/v1/fleets/{loaded.fleet_id}/ranking", params={"from": "2030-01-01"}, headers=_h(loaded.manager)
    ).json()
    assert rank["has_data"] is False and rank["drivers"] == []
    png = client.get(f"/v1/drivers/{did}/charts/state_a.png", params={"from": "2030-01-01"}, headers=_h(loaded.manager))
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"


def test_period_selects_trips_by_start(client, loaded, trips):
    did = next(iter(loaded.driver_ids.values()))
    name = next(n for n, i in loaded.driver_ids.items() if i == did)
    mine = sorted(t.truth.start_s for t in trips[:8] if t.truth.driver == name)
    r = client.get(f"/v1/drivers/{did}/report", params={"from": mine[1], "to": mine[-1]}, headers=_h(loaded.manager))
    assert r.json()["figures"]["n_trips"] == len(mine) - 2


def test_csv_export_matches_json(client, loaded):
    """Driver report CSV: one wide row whose cells are the JSON figures (shares in percent)."""
    did = next(iter(loaded.driver_ids.values()))
    doc = client.get(f"/v1/drivers/{did}/report", headers=_h(loaded.manager)).json()
    r = client.get(f"/v1/drivers/{did}/report", params={"format": "csv"}, headers=_h(loaded.manager))
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert len(rows) == 1
    row = rows[0]
    f = doc["figures"]
    assert float(row["fuel_used_l [L]"]) == pytest.approx(f["fuel_used_l"]["value"])
    assert float(row["l_per_100km [L/100 km]"]) == pytest.approx(f["l_per_100km"]["value"])
    assert float(row["idle_share [%]"]) == pytest.approx(100 * f["idle_share"]["value"])
    assert float(row["adjusted_l_per_100km [L/100 km]"]) == pytest.approx(doc["adjusted_l_per_100km"]["value"])
    for x in doc["findings"]:
        assert x["message"] in row["coaching"]


@pytest.mark.parametrize("fmt", ["png", "svg"])
def test_every_chart_renders(client, loaded, fmt):
    did = next(iter(loaded.driver_ids.values()))
    for name in ChartName:
        r = client.get(f"/v1/drivers/{did}/charts/{name.value}.{fmt}", headers=_h(loaded.manager))
        assert r.status_code == 200, (name, r.text[:200])
        if fmt == "png":
            assert r.headers["content-type"] == "image/png" and r.content[:8] == b"\x89PNG\r\n\x1a\n"
        else:
            assert r.headers["content-type"] == "image/svg+xml"
            assert ET.fromstring(r.content).tag.endswith("svg")
    bad = client.get(f"/v1/drivers/{did}/charts/speed_pdf.gif", headers=_h(loaded.manager))
    assert bad.status_code == 422 and "'fmt'" in bad.json()["message"]


def test_openapi_documents_the_report_api(client):
    spec = client.get("/openapi.json").json()
    for path in (
        "/v1/drivers/{driver_id}/report",
        "/v1/trucks/{truck_id}/report",
        "/v1/fleets/{fleet_id}/report",
        "/v1/fleets/{fleet_id}/ranking",
        "/v1/drivers/{driver_id}/charts/{name}.{fmt}",
        "/dashboard",
    ):
        op = spec["paths"][path]["get"]
        assert op.get("summary"), path
    rep = spec["paths"]["/v1/drivers/{driver_id}/report"]["get"]
    assert rep["responses"]["200"]["content"]["application/json"]["schema"]["$ref"].endswith("ReportPublic")
    assert "text/csv" in rep["responses"]["200"]["content"]
    params = {p["name"] for p in rep["parameters"]}
    assert {"from", "to", "format", "compare_to"} <= params
    assert spec["components"]["schemas"]["Figures"]["properties"]["state_a_share"]["description"]


def test_report_sees_new_and_rerun_trips(client, engine, loaded, trips):
    from service.db import session_scope
    from service.models import TripResult

    fid = loaded.fleet_id
    r0 = client.get(f"/v1/fleets/{fid}/report", headers=_h(loaded.manager))
    before = r0.json()["figures"]
    etag = r0.headers["etag"]
    # the same document again: 304 without a body for a client that has it
    again = client.get(f"/v1/fleets/{fid}/report", headers={**_h(loaded.manager), "If-None-Match": etag})
    assert again.status_code == 304 and again.content == b"" and again.headers["etag"] == etag
    with session_scope(engine) as s:
        s.query(TripResult).filter(TripResult.trip_id == loaded.trip_ids[0]).delete()
    r1 = client.get(f"/v1/fleets/{fid}/report", headers={**_h(loaded.manager), "If-None-Match": etag})
    assert r1.status_code == 200 and r1.headers["etag"] != etag
    after = r1.json()["figures"]
    assert after["n_trips"] == before["n_trips"] - 1
    assert after["fuel_used_l"]["value"] == pytest.approx(
        before["fuel_used_l"]["value"] - trips[0].result.summary["fuel_used_l"]
    )


def test_me_lists_the_fleet(client, loaded):
    me = client.get("/v1/me", headers=_h(loaded.manager)).json()
    assert me["role"] == "manager" and me["fleet_id"] == loaded.fleet_id
    assert {d["name"] for d in me["drivers"]} == set(loaded.driver_ids)


def test_report_is_consistent_with_the_trip_results_of_an_ingested_trip(client, fleet, engine, env_settings, trips):
    """The real path: a logger posts an emulated trip, the worker processes it, the report adds it up."""
    from pipelines.packets import packetize
    from service.loggerclient import LoggerClient
    from service.worker import Worker

    lc = LoggerClient("http://testserver", fleet.device_key, client=client)
    rep = lc.send_all(packetize(trips[0].raw, 10.0))
    assert rep.rejected == 0
    Worker(engine, poll_s=0.05).run(once=True)
    trip_id = client.get("/v1/trips", headers=fleet.h(fleet.manager)).json()[0]["id"]
    res = client.get(f"/v1/trips/{trip_id}/results", headers=fleet.h(fleet.manager)).json()
    assert res["status"] == "done"
    doc = client.get(f"/v1/drivers/{fleet.driver_id}/report", headers=fleet.h(fleet.manager)).json()
    f = doc["figures"]
    assert f["n_trips"] == 1
    assert f["fuel_used_l"]["value"] == pytest.approx(res["summary"]["fuel_used_l"])
    assert f["distance_km"]["value"] * 1000 == pytest.approx(res["summary"]["distance_m"])
    for k, v in res["state_a"].items():
        assert f["state_a_share"][k]["value"] == pytest.approx(v["share"], abs=0.01)
    assert f["fuel_used_l"]["value"] == pytest.approx(trips[0].truth.fuel_used_l, rel=0.02)
