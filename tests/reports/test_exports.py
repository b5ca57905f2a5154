"""Spreadsheet exports (issue 15 item 3): ranking, trip list, driver and fleet reports as wide CSV / XLSX
(one row per driver or trip); an unknown ``format`` is a 422 naming the allowed values. Runs on SQLite and
PostgreSQL (the ``engine`` fixture); the data are the first 8 trips of the emulated month (seed 11)."""

from __future__ import annotations

import csv
import io

import pytest
from openpyxl import load_workbook

from tests.reports.emulated import emulated_fleet, load_fleet

pytestmark = pytest.mark.isolated(group="reports-month")


@pytest.fixture(scope="module")
def trips():
    return emulated_fleet()


@pytest.fixture
def loaded(engine, trips):
    return load_fleet(engine, trips[:8])


def _h(tok: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {tok}"}


def _csv(r) -> list[dict[str, str]]:
    assert r.status_code == 200, r.text[:300]
    assert r.headers["content-type"].startswith("text/csv")
    assert "attachment" in r.headers["content-disposition"]
    return list(csv.DictReader(io.StringIO(r.text)))


def _xlsx(r) -> list[dict]:
    assert r.status_code == 200, r.text[:300]
    assert r.headers["content-type"].startswith("application/vnd.openxmlformats")
    ws = load_workbook(io.BytesIO(r.content)).active
    rows = list(ws.iter_rows(values_only=True))
    return [dict(zip(rows[0], row, strict=True)) for row in rows[1:]]


def test_ranking_csv_and_xlsx_are_one_row_per_driver_in_rank_order(client, loaded):
    url = f"/v1/fleets/{loaded.fleet_id}/ranking"
    rank = client.get(url, headers=_h(loaded.manager)).json()
    assert rank["drivers"]
    for rows in (
        _csv(client.get(url, params={"format": "csv"}, headers=_h(loaded.manager))),
        _xlsx(client.get(url, params={"format": "xlsx"}, headers=_h(loaded.manager))),
    ):
        assert [int(r["driver_id"]) for r in rows] == [d["driver_id"] for d in rank["drivers"]]
        for r, d in zip(rows, rank["drivers"], strict=True):
            assert int(r["rank"]) == d["rank"] and r["name"] == d["name"]
            assert float(r["adjusted_l_per_100km [L/100 km]"]) == pytest.approx(d["adjusted_l_per_100km"]["value"])
            assert float(r["idle_share [%]"]) == pytest.approx(100 * d["idle_share"]["value"])
            assert float(r["band_distance_share.urban [%]"]) == pytest.approx(
                100 * d["band_distance_share"]["urban"]["value"]
            )


def test_fleet_report_csv_is_wide_one_row_per_driver_plus_the_fleet(client, loaded):
    url = f"/v1/fleets/{loaded.fleet_id}/report"
    doc = client.get(url, headers=_h(loaded.manager)).json()
    rows = _csv(client.get(url, params={"format": "csv"}, headers=_h(loaded.manager)))
    drivers = [r for r in rows if r["kind"] == "driver"]
    assert {r["name"] for r in drivers} == set(loaded.driver_ids)
    assert rows[-1]["kind"] == "fleet"
    assert float(rows[-1]["fuel_used_l [L]"]) == pytest.approx(doc["figures"]["fuel_used_l"]["value"])
    assert sum(float(r["fuel_used_l [L]"]) for r in drivers) == pytest.approx(doc["figures"]["fuel_used_l"]["value"])
    for r in drivers:
        rep = client.get(f"/v1/drivers/{r['id']}/report", headers=_h(loaded.manager)).json()
        assert float(r["l_per_100km [L/100 km]"]) == pytest.approx(rep["figures"]["l_per_100km"]["value"])
    # no section,key,value shape: every row has the same columns, with units in the header
    assert "section" not in rows[0] and "distance_km [km]" in rows[0]
    x = _xlsx(client.get(url, params={"format": "xlsx"}, headers=_h(loaded.manager)))
    assert [r["name"] for r in x] == [r["name"] for r in rows]


def test_trip_list_csv_and_xlsx(client, loaded):
    trips = client.get("/v1/trips", headers=_h(loaded.manager)).json()
    rows = _csv(client.get("/v1/trips", params={"format": "csv"}, headers=_h(loaded.manager)))
    assert [int(r["id"]) for r in rows] == [t["id"] for t in trips]
    assert [r["code"] for r in rows] == [t["code"] for t in trips]
    assert [float(r["start_s"]) for r in rows] == [t["start_s"] for t in trips]
    x = _xlsx(client.get("/v1/trips", params={"format": "xlsx"}, headers=_h(loaded.manager)))
    assert [r["id"] for r in x] == [t["id"] for t in trips]


@pytest.mark.parametrize("path", ["/v1/fleets/{fid}/ranking", "/v1/fleets/{fid}/report", "/v1/trips"])
def test_unknown_format_is_422_naming_the_allowed_values(client, loaded, path):
    r = client.get(path.format(fid=loaded.fleet_id), params={"format": "pdf"}, headers=_h(loaded.manager))
    assert r.status_code == 422
    msg = r.json()["message"]
    assert "'format'" in msg
    for allowed in ("json", "csv", "xlsx"):
        assert allowed in msg, msg
