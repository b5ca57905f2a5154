"""Simulator sessions and driver fits through the API and the worker (issue 8)."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.drivermodel.cycles import reference_cycle
from pipelines.drivermodel.sessions import session_from_result, session_to_csv
from pipelines.drivermodel.tasks import DriverWeights, drive_cycle_scenario, simulate
from service.worker import Worker


@pytest.fixture(scope="module")
def planted_session_csv() -> tuple[str, float]:
    """A drive-cycle session synthesised by the model itself with a planted q1s."""
    q1s = 300.0
    cycle = reference_cycle(0.02).truncate(60.0)
    r = simulate(drive_cycle_scenario(cycle.speed_mps, 0.02), DriverWeights(q1s=q1s))
    s = session_from_result(r, name="planted")
    return session_to_csv(s), q1s


def test_session_import_fit_and_errors(client, fleet, engine, env_settings, planted_session_csv):
    text, q1s = planted_session_csv
    h = {**fleet.h(fleet.analyst), "Content-Type": "text/csv"}
    r = client.post(f"/v1/sessions?driver={fleet.driver_id}", content=text, headers=h)
    assert r.status_code == 201, r.text
    sess = r.json()
    assert sess["task"] == "drive-cycle" and sess["metrics"]["rms_speed_error_mps"] >= 0
    # bad sessions: missing column, wrong units, wrong content type, manager role, other fleet's driver
    bad = text.replace("pedal_force_n", "force", 1)
    r = client.post(f"/v1/sessions?driver={fleet.driver_id}", content=bad, headers=h)
    assert r.status_code == 422 and "pedal_force_n" in r.json()["message"]
    lines = text.splitlines()
    hdr = lines[0].split(",")
    i = hdr.index("pedal_position_rad")
    pct = [lines[0]] + [
        ",".join(str(float(v) * 100 / 0.36) if k == i else v for k, v in enumerate(ln.split(","))) for ln in lines[1:]
    ]
    r = client.post(f"/v1/sessions?driver={fleet.driver_id}", content="\n".join(pct), headers=h)
    assert r.status_code == 422 and "rad" in r.json()["message"]
    r = client.post(
        f"/v1/sessions?driver={fleet.driver_id}",
        content=text,
        headers={**fleet.h(fleet.analyst), "Content-Type": "application/json"},
    )
    assert r.status_code == 415
    r = client.post(
        f"/v1/sessions?driver={fleet.driver_id}",
        content=text,
        headers={**fleet.h(fleet.manager), "Content-Type": "text/csv"},
    )
    assert r.status_code == 403
    from tests.conftest import make_fleet

    other = make_fleet(engine, "Other", "OT-1")
    r = client.post(f"/v1/sessions?driver={other.driver_id}", content=text, headers=h)
    assert r.status_code == 404

    # fit: bad requests are rejected at submission, a good one runs as a job
    url = f"/v1/drivers/{fleet.driver_id}/fits"
    assert client.post(url, json={}, headers=fleet.h(fleet.analyst)).status_code == 422
    assert (
        client.post(
            url, json={"session_ids": [sess["id"]], "weights": ["q9"]}, headers=fleet.h(fleet.analyst)
        ).status_code
        == 422
    )
    assert client.post(url, json={"session_ids": [99999]}, headers=fleet.h(fleet.analyst)).status_code == 404
    r = client.post(url, json={"session_ids": [sess["id"]], "weights": ["q1s"]}, headers=fleet.h(fleet.analyst))
    assert r.status_code == 202, r.text
    fit = r.json()
    assert fit["status"] == "queued"
    Worker(engine, poll_s=0.05).run(once=True)
    done = client.get(f"{url}/{fit['id']}", headers=fleet.h(fleet.manager)).json()
    assert done["status"] == "done", done
    res = done["result"]
    assert 1 / 1.5 <= res["weights"]["q1s"] / q1s <= 1.5  # identifiability on a planted, noise-free session
    assert res["gamma"] < 0.05 and isinstance(res["converged"], bool)
    assert (
        client.get(f"/v1/drivers/{other.driver_id}/fits/{fit['id']}", headers=other.h(other.manager)).status_code == 404
    )
    assert np.isfinite(res["gamma"])
    listed = client.get(f"{url}", headers=fleet.h(fleet.manager)).json()
    assert [f["id"] for f in listed] == [fit["id"]]
    png = client.get(f"{url}/{fit['id']}/charts/fit.png", headers=fleet.h(fleet.manager))
    assert png.status_code == 200 and png.content[:4] == b"\x89PNG"
