"""Manager language on manager pages (issue 15 item 6): no thesis figure/section references or issue numbers
in what a fleet manager reads (dashboard text, report messages and coaching, chart labels); speeds in km/h,
histograms as % of driving time. Synthetic aggregates from tests/reports/test_service.py's generator."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from service.reports import charts
from service.reports import service as svc
from tests.reports.test_service import fleet_of, synthetic_trip

STATIC = Path(__file__).resolve().parents[2] / "service/dashboard/static"
ANALYST = re.compile(
    r"Fig(ure)?s?\.? ?\d-\d|§ ?\d|\(issue \d+\)|issue \d+|Table \d-\d|Group [AB]\b|probability density"
)


def _visible(js: str) -> str:
    """The JS source without comments (string literals are what the page shows)."""
    js = re.sub(r"/\*.*?\*/", "", js, flags=re.S)
    return re.sub(r"(?m)^\s*//.*$", "", js)


@pytest.mark.parametrize("name", ["app.js", "index.html"])
def test_dashboard_text_has_no_analyst_references(name):
    text = (STATIC / name).read_text()
    if name.endswith(".js"):
        text = _visible(text)
    assert not ANALYST.search(text), ANALYST.search(text)
    assert 'm/s"' not in text and "[m/s]" not in text


def _fleet():
    good = synthetic_trip(mass_kg=40_000, band_km={"rural": 30, "motorway": 60}, efficiency=1, cruise_share=0.6)
    bad = synthetic_trip(mass_kg=40_000, band_km={"rural": 30, "motorway": 60}, efficiency=1.1, hp_s=400) | {
        "harsh_brake": 5
    }
    return fleet_of({0: [good], 1: [good], 2: [bad]})


def test_report_messages_and_findings_are_in_manager_language():
    fp = _fleet()
    doc = svc.report_doc(fp, "driver", 2, "D2")
    assert {f["kind"] for f in doc["findings"]} >= {"cruise_control", "high_pedal", "harsh_braking"}
    texts = [f["message"] for f in doc["findings"]] + [json.dumps(f["evidence"]) for f in doc["findings"]]
    texts += [svc.ranking_doc(fp)["comparability"]["summary"], json.dumps(doc["score"])]
    for t in texts:
        assert not ANALYST.search(t), t
        assert " m/s " not in t and "m/s)" not in t, t
    hp = next(f for f in doc["findings"] if f["kind"] == "high_pedal")
    assert "72 km/h" in hp["message"]


def test_empty_period_does_not_claim_comparable_work():
    fp = fleet_of({})
    rank = svc.ranking_doc(fp)
    assert rank["comparability"]["comparable"] is False
    assert "comparable" not in rank["comparability"]["summary"].replace("nothing to compare", "")


def test_chart_axes_are_km_per_h_and_percent_of_time():
    fp = _fleet()
    doc = svc.report_doc(fp, "driver", 2, "D2")
    doc = doc | {"figures": doc["figures"] | {"speed_pdf": [1.0 / 35] * 35}}
    svg = charts.render("speed_pdf", doc, "svg").decode()
    assert "km/h" in svg and "% of driving time" in svg
    assert "m/s" not in svg and "probability density" not in svg
    for name in charts.ChartName:
        out = charts.render(name, doc, "svg").decode()
        assert not ANALYST.search(out), name
