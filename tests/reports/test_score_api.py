"""The driver score through the API (SQLite and PostgreSQL): in the driver report with its sub-scores and
formulas, its change against the previous period of equal length, the ranking sorted by score, the score
in the ranking CSV. Data: the first 16 trips of the emulated month (seed 11)."""

from __future__ import annotations

import csv
import io

import pytest

from tests.reports.emulated import emulated_fleet, load_fleet

pytestmark = pytest.mark.isolated(group="reports-month")


@pytest.fixture(scope="module")
def trips():
    return emulated_fleet()


@pytest.fixture
def loaded(engine, trips):
    return load_fleet(engine, trips[:16])


def _h(tok: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {tok}"}


def test_driver_report_has_the_score_and_its_change_against_the_previous_equal_period(client, loaded, trips):
    starts = sorted(t.truth.start_s for t in trips[:16])
    t0, t1 = starts[0], starts[-1] + 1.0
    mid = (t0 + t1) / 2
    did = next(iter(loaded.driver_ids.values()))
    h = _h(loaded.manager)
    open_doc = client.get(f"/v1/drivers/{did}/report", headers=h).json()["score"]
    assert 0 <= open_doc["score"]["value"] <= 100
    assert set(open_doc["sub_scores"]) == {
        "anticipation",
        "pedal_at_speed",
        "cruise",
        "idling",
        "harsh_events",
        "overspeed",
    }
    for sub in open_doc["sub_scores"].values():
        assert sub["description"] and sub["input"]["status"] in ("measured", "estimated")
    assert open_doc["change"]["status"] == "missing" and "'from' and 'to'" in open_doc["change"]["reason"]
    later = client.get(f"/v1/drivers/{did}/report", params={"from": mid, "to": t1}, headers=h).json()["score"]
    before = client.get(f"/v1/drivers/{did}/report", params={"from": 2 * mid - t1, "to": mid}, headers=h).json()
    assert later["previous_period"]["from_s"] == pytest.approx(2 * mid - t1)
    assert later["previous_period"]["to_s"] == pytest.approx(mid)
    assert before["has_data"]  # the first half of the trips
    assert later["change"]["value"] == pytest.approx(later["score"]["value"] - before["score"]["score"]["value"])


def test_ranking_sorts_by_score_and_exports_it(client, loaded):
    url = f"/v1/fleets/{loaded.fleet_id}/ranking"
    h = _h(loaded.manager)
    by_fuel = client.get(url, headers=h).json()
    by_score = client.get(url, params={"sort": "score"}, headers=h).json()
    assert by_score["sort"] == "score" and by_fuel["sort"] == "adjusted_fuel"
    scores = [d["score"]["value"] for d in by_score["drivers"]]
    assert scores == sorted(scores, reverse=True)
    assert [d["rank"] for d in by_score["drivers"]] == list(range(1, len(scores) + 1))
    assert {d["driver_id"] for d in by_score["drivers"]} == {d["driver_id"] for d in by_fuel["drivers"]}
    for d in by_score["drivers"]:
        rep = client.get(f"/v1/drivers/{d['driver_id']}/report", headers=h).json()
        assert d["score"]["value"] == pytest.approx(rep["score"]["score"]["value"])
    rows = list(csv.DictReader(io.StringIO(client.get(url, params={"sort": "score", "format": "csv"}, headers=h).text)))
    assert [float(r["score [points]"]) for r in rows] == pytest.approx(scores)
    assert client.get(url, params={"sort": "name"}, headers=h).status_code == 422
