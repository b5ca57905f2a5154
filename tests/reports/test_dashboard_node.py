"""The dashboard script (service/dashboard/static/app.js) run under node with a minimal DOM
(tests/reports/dom_stub.js), fed with real report documents of a fleet with an FMS driver and a GPS-only
driver (tests/reports/test_measured.py's emulated trip, seed 23): the GPS-only driver's fuel, cruise and
coaching read "not measured", never 0; the score renders with the sub-scores left out; the ranking shows the
score. Headless Chromium tests (tests/browser) cover the real browser where Chromium is installed."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from service.reports import service as svc
from service.reports.charts import ChartName
from service.reports.schemas import RankingPublic, ReportPublic
from tests.reports.test_measured import _aggregates, _fleet

ROOT = Path(__file__).resolve().parents[2]
NODE = shutil.which("node")
pytestmark = pytest.mark.skipif(NODE is None, reason="node is not installed")


def _docs() -> dict:
    full, gps, _ = _aggregates()
    fp = _fleet({1: [full], 3: [gps]})
    data: dict = {
        "/v1/me": {"role": "manager", "fleet_id": 1, "drivers": [], "trucks": []},
        "/v1/fleets/1/ranking": json.loads(RankingPublic.model_validate(svc.ranking_doc(fp)).model_dump_json()),
        "/v1/fleets/1/report": json.loads(
            ReportPublic.model_validate(svc.report_doc(fp, "fleet", 1, "F")).model_dump_json(by_alias=True)
        ),
        "/v1/trips": [],
    }
    for d in (1, 3):
        doc = svc.report_doc(fp, "driver", d, f"D{d}")
        data[f"/v1/drivers/{d}/report"] = json.loads(ReportPublic.model_validate(doc).model_dump_json(by_alias=True))
        data[f"/v1/drivers/{d}/fits"] = []
        for name in ChartName:
            data[f"/v1/drivers/{d}/charts/{name.value}.png"] = {}
    return data


def _run(tmp_path: Path, hash_: str) -> dict:
    p = tmp_path / "data.json"
    p.write_text(json.dumps(_docs()))
    out = subprocess.run(
        [NODE, str(ROOT / "tests/reports/dom_stub.js"), str(ROOT / "service/dashboard/static/app.js"), str(p), hash_],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return json.loads(out.stdout)


def _walk(node: dict):
    yield node
    for c in node.get("children", []):
        if isinstance(c, dict) and "tag" in c:
            yield from _walk(c)


def _text(node: dict) -> str:
    return node.get("text", "") + "".join(
        _text(c) if "tag" in c else c.get("text", "") for c in node.get("children", []) if isinstance(c, dict)
    )


def _kpis(dom: dict) -> dict[str, str]:
    out = {}
    for n in _walk(dom):
        if "data-key" in n["attrs"]:
            out[n["attrs"]["data-key"]] = _text(n["children"][1])
    return out


def test_gps_only_driver_page_shows_not_measured(tmp_path):
    res = _run(tmp_path, "#/driver/3")
    assert res["view"] == "driver", res
    k = _kpis(res["dom"])
    for key in ("fuel_used_l", "l_per_100km", "cruise_share_time", "co2_kg", "adjusted_l_per_100km", "mean_mass_kg"):
        assert k[key] == "not measured", (key, k[key])
    assert k["distance_km"] not in ("not measured", "0.0")
    text = _text(res["dom"])
    assert "Not coached (not measured): cruise control, pedal at speed" in text
    assert "at or better than the fleet median on cruise control" not in text
    assert "left out of the score" in text and "score /100" in text


def test_fms_driver_page_shows_numbers_and_the_score(tmp_path):
    res = _run(tmp_path, "#/driver/1")
    k = _kpis(res["dom"])
    assert float(k["l_per_100km"]) > 0 and float(k["score"]) > 0
    assert k["idle_share"].endswith("%")


def test_fleet_page_ranks_with_score_and_not_measured_cells(tmp_path):
    res = _run(tmp_path, "#/fleet")
    assert res["view"] == "fleet", res
    rows = [n for n in _walk(res["dom"]) if "data-driver-id" in n["attrs"]]
    assert [r["attrs"]["data-driver-id"] for r in rows] == ["1", "3"]
    cells = {c["attrs"].get("class"): _text(c) for c in rows[1]["children"] if isinstance(c, dict) and "attrs" in c}
    assert cells["l100"] == "not measured" and cells["cruise"] == "not measured"
    assert float(cells["score"]) > 0
    weeks = [n for n in _walk(res["dom"]) if n["attrs"].get("class") == "week"]
    assert weeks and all(float(w["attrs"]["data-value"]) > 0 for w in weeks)  # the fuel trend never plots 0
