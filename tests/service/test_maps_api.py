"""Truck maps through the CLI, the worker and the API (issue 5)."""

from __future__ import annotations

import json

import pytest

from pipelines.emulator.fleet import FleetConfig, simulate_fleet
from service.cli import main
from service.worker import Worker
from tests.service.factories import post_trips

CFG = FleetConfig(trucks=1, days=2, seed=8, trips_per_day=(2, 2), motorway_km=3, rural_km=2, urban_features=2, routes=1)


@pytest.fixture(scope="module")
def trips():
    return list(simulate_fleet(CFG))


def test_planned_trip_count_is_what_the_emulator_yields(trips):
    from pipelines.emulator.fleet import planned_trip_count

    assert planned_trip_count(CFG) == len(trips)  # simulate-fleet's progress total (issue 18)


def test_fit_maps_version_and_charts(client, fleet, engine, env_settings, trips, capsys):
    post_trips(client, fleet.device_key, [t.raw for t in trips])
    h = fleet.h(fleet.manager)
    assert client.get(f"/v1/trucks/{fleet.truck_id}/maps", headers=h).json()["latest"] is None
    rc = main(["fit", "maps", "--truck", fleet.registration, "--mass-band", "30000,45000", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["version"] == 1 and out["n_trips"] == len(trips)
    assert out["traction"]["r2"] is not None and 0 < out["traction"]["lag_hz"] < 20
    maps = client.get(f"/v1/trucks/{fleet.truck_id}/maps", headers=h).json()
    assert maps["latest"]["version"] == 1 and len(maps["versions"]) == 1
    full = client.get(f"/v1/trucks/{fleet.truck_id}/maps/1", headers=h).json()
    assert full["traction"]["bins"] and "coefficients" in json.dumps(full["traction"])
    for name in ("traction_surface", "traction_std"):
        r = client.get(f"/v1/trucks/{fleet.truck_id}/maps/1/charts/{name}.png", headers=h)
        assert r.status_code == 200 and r.content[:8] == b"\x89PNG\r\n\x1a\n", name
    assert client.get(f"/v1/trucks/{fleet.truck_id}/maps/1/charts/nope.png", headers=h).status_code == 404
    assert client.get(f"/v1/trucks/{fleet.truck_id}/maps/9", headers=h).status_code == 404
    # a refit through the API runs on the worker and makes version 2
    r = client.post(f"/v1/trucks/{fleet.truck_id}/maps/refit", headers=fleet.h(fleet.analyst))
    assert r.status_code == 202
    assert client.post(f"/v1/trucks/{fleet.truck_id}/maps/refit", headers=h).status_code == 403
    Worker(engine, poll_s=0.05).run(once=True)
    assert client.get(f"/v1/trucks/{fleet.truck_id}/maps", headers=h).json()["latest"]["version"] == 2
    # no band given: the fuel map's band is the busiest 200 kg of this truck's own data (issue 18)
    v2 = client.get(f"/v1/trucks/{fleet.truck_id}/maps/2", headers=h).json()
    if v2["fuel"] is not None:
        lo, hi = v2["fuel"]["mass_band_kg"]
        assert (hi - lo == 200.0 and (lo, hi) != (41800.0, 42000.0)) or "busiest" in json.dumps(v2["problems"])
    else:
        assert "busiest 200 kg band" in v2["problems"]["fuel"], v2["problems"]
    from tests.conftest import make_fleet

    other = make_fleet(engine, "Other", "OT-3")
    assert client.get(f"/v1/trucks/{fleet.truck_id}/maps", headers=other.h(other.manager)).status_code == 404
    # a truck without trips: insufficient data, named
    assert main(["fit", "maps", "--truck", "OT-3"]) == 2
    assert "insufficient data" in capsys.readouterr().err
