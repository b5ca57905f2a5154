"""Route/role audit: every route of the app, tried by every kind of caller, behaves as ``service.access`` says.

The routes are enumerated from the application itself (``service.access.iter_routes``), so a new endpoint
without a rule fails ``test_every_route_has_a_rule``; every rule is then checked against the real
behaviour for anonymous callers, a device, each role of fleet A, the global admin and fleet B's
credentials (objects named by the request belong to fleet A). ``test_audit_detects_a_changed_rule``
shows the audit fails when a rule is removed or altered.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from service.access import POLICY, AccessRule, Audience, Caller, expected, iter_routes, stale_rules, unruled_routes
from service.admin import service as svc
from service.db import session_scope
from service.models import Role, Simulation, TruckMap
from tests.conftest import FleetFixture, make_fleet
from tests.service.factories import make_packet


@dataclass
class World:
    """Fleet A (the owner of every object the requests name), fleet B, a global admin, spare credentials."""

    a: FleetFixture
    b: FleetFixture
    global_admin: str
    trip_id: int
    spare_token_id: int
    spare_device_id: int
    fit_id: int | None
    geofence_id: int
    sim_id: int
    counter: itertools.count

    def headers(self, caller: Caller) -> dict[str, str]:
        match caller:
            case Caller.ANONYMOUS:
                return {}
            case Caller.DEVICE:
                return self.a.dev
            case Caller.DEVICE_B:
                return self.b.dev
            case Caller.GLOBAL_ADMIN:
                return {"Authorization": f"Bearer {self.global_admin}"}
        fx = self.b if caller.value.endswith("_b") else self.a
        return fx.h(getattr(fx, caller.value.removesuffix("_b")))


def build_world(client: Any, engine: Any, global_admin: str) -> World:
    a = make_fleet(engine, "Fleet A", "HW-A1")
    b = make_fleet(engine, "Fleet B", "HW-B1")
    t0 = float(int(time.time()) - 3600)
    r = client.post(
        "/v1/ingest/packets",
        json=make_packet(0, t0, np.random.default_rng(0), signals=("wheel_speed", "engine_speed"), ignition_on=True),
        headers=a.dev,
    )
    assert r.status_code == 201, r.text
    with session_scope(engine) as s:
        spare_tok = svc.create_token(s, a.fleet_id, "manager", "spare").id
        spare_dev = svc.create_device(s, a.truck_id).id
    trip_id = r.json()["trip_ids"][0]
    fit = client.post(f"/v1/drivers/{a.driver_id}/fits", json={"trip_ids": [trip_id]}, headers=a.h(a.analyst))
    fit_id = fit.json()["id"] if fit.status_code == 202 else None
    r = client.post("/v1/geofences", json=geofence_doc("A"), headers=a.h(a.analyst))
    assert r.status_code == 201, r.text
    with session_scope(engine) as s:  # a map version row, as a refit job would write it
        s.add(
            TruckMap(
                fleet_id=a.fleet_id,
                truck_id=a.truck_id,
                version=1,
                status="partial",
                trip_ids=[],
                problems={"traction": "no trips"},
            )
        )
        sim = Simulation(fleet_id=a.fleet_id, request={"scenario": "cycle:cshvr"}, job_ids=[])
        s.add(sim)
        s.flush()
        sim_id = sim.id
    return World(a, b, global_admin, trip_id, spare_tok, spare_dev, fit_id, r.json()["id"], sim_id, itertools.count(1))


def geofence_doc(tag: str) -> dict[str, Any]:
    """A small roundabout: border polygon, one entry and one exit point (WGS84 lon, lat)."""
    lon, lat, d = 5.10, 52.09, 0.0008
    ring = [[lon - d, lat - d], [lon + d, lat - d], [lon + d, lat + d], [lon - d, lat + d], [lon - d, lat - d]]
    return {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {"role": "border", "id": f"rb-{tag}", "name": f"Roundabout {tag}"},
                "geometry": {"type": "Polygon", "coordinates": [ring]},
            },
            {
                "type": "Feature",
                "properties": {"role": "entry", "name": "north"},
                "geometry": {"type": "Point", "coordinates": [lon, lat + d]},
            },
            {
                "type": "Feature",
                "properties": {"role": "exit", "name": "south"},
                "geometry": {"type": "Point", "coordinates": [lon, lat - d]},
            },
        ],
    }


def session_csv() -> str:
    """A small valid drive-cycle simulator session (pipelines/drivermodel/sessions.py format)."""
    t = np.arange(0.0, 30.0, 0.1)
    rows = ["time_s,pedal_position_rad,pedal_force_n,feedback_force_n,speed_mps,target_speed_mps"]
    rows += [f"{x:.1f},{0.1 + 0.05 * np.sin(x):.4f},{20 + 5 * np.sin(x):.3f},0,{15 + np.sin(x / 5):.3f},16" for x in t]
    return "\n".join(rows) + "\n"


def path_params(w: World, path: str) -> dict[str, str]:
    """Concrete values for the path parameters: fleet A's objects (spare credentials for revocations)."""
    values = {
        "trip_id": w.trip_id,
        "driver_id": w.a.driver_id,
        "truck_id": w.a.truck_id,
        "fleet_id": w.a.fleet_id,
        "fleet": w.a.fleet_id,
        "device_id": w.spare_device_id,
        "token_id": w.spare_token_id,
        "fmt": "png",
        "fit_id": w.fit_id,
        "geofence_id": w.geofence_id,
        "sim_id": w.sim_id,
        "version": 1,
        "entry": "north",
        "exit": "south",
        "package": "leaflet",
        "name": "leaflet.js"
        if "/vendor/" in path
        else "index.html"
        if path.startswith("/dashboard")
        else "traction_surface"
        if "/maps/" in path
        else "states_a"
        if "/routes/" in path
        else "speed_pdf",
    }
    return {k: str(v) for k, v in values.items() if "{" + k + "}" in path}


def bodies(w: World) -> dict[tuple[str, str], Callable[[], dict[str, Any]]]:
    """A valid body per writing route (fresh names and sequence numbers each call)."""
    a = w.a
    return {
        ("POST", "/v1/ingest/packets"): lambda: make_packet(
            1000 + next(w.counter), time.time() - 1800, np.random.default_rng(1), signals=("wheel_speed",)
        ),
        ("POST", "/v1/admin/fleets"): lambda: {"name": f"New fleet {next(w.counter)}"},
        ("PATCH", "/v1/admin/fleets/{fleet}"): lambda: {"time_zone": "Europe/London"},
        ("POST", "/v1/admin/trucks"): lambda: {"fleet": str(a.fleet_id), "registration": f"NEW-{next(w.counter)}"},
        ("POST", "/v1/admin/drivers"): lambda: {"fleet": str(a.fleet_id), "name": f"Driver {next(w.counter)}"},
        ("POST", "/v1/admin/assignments"): lambda: {
            "truck": str(a.truck_id),
            "driver": str(a.driver_id),
            "from_s": 0.0,
        },
        ("POST", "/v1/admin/devices"): lambda: {"truck": str(a.truck_id)},
        ("POST", "/v1/admin/tokens"): lambda: {"fleet": str(a.fleet_id), "role": "analyst"},
        ("PUT", "/v1/admin/trips/{trip_id}/weighbridge"): lambda: {"mass_kg": 32000.0},
        ("POST", "/v1/drivers/{driver_id}/fits"): lambda: {"trip_ids": [w.trip_id]},
        ("POST", "/v1/geofences"): lambda: geofence_doc(f"n{next(w.counter)}"),
    }


def call(client: Any, w: World, method: str, path: str, caller: Caller) -> Any:
    url = path.format(**path_params(w, path))
    body = bodies(w).get((method, path))
    kwargs: dict[str, Any] = {"headers": w.headers(caller), "follow_redirects": False}
    if (method, path) == ("POST", "/v1/sessions"):
        kwargs["headers"] = {**kwargs["headers"], "Content-Type": "text/csv"}
        kwargs["content"] = session_csv()
        kwargs["params"] = {"driver": w.a.driver_id}
    elif method in ("POST", "PUT", "PATCH"):
        kwargs["json"] = body() if body is not None else {}
    return client.request(method, url, **kwargs)


def outcome(status: int) -> Any:
    return status if status in (401, 403, 404) else "allow"


def audit(client: Any, w: World, routes: list[tuple[str, str]], policy: dict[tuple[str, str], AccessRule]) -> list[str]:
    """Every mismatch between the policy and the behaviour, as readable lines (empty = as documented)."""
    problems: list[str] = []
    for method, path in routes:
        rule = policy.get((method, path))
        if rule is None:
            problems.append(f"{method} {path}: no access rule")
            continue
        statuses: dict[Caller, int] = {}
        for caller in Caller:
            r = call(client, w, method, path, caller)
            statuses[caller] = r.status_code
            if r.status_code >= 500:
                problems.append(f"{method} {path} as {caller}: HTTP {r.status_code}")
                continue
            if rule.audience == Audience.PUBLIC:
                continue
            want, got = expected(rule, caller), outcome(r.status_code)
            if want != got:
                problems.append(
                    f"{method} {path} as {caller}: expected {want}, got HTTP {r.status_code} {r.text[:120]}"
                )
        if rule.audience == Audience.PUBLIC and (
            len(set(statuses.values())) != 1 or statuses[Caller.ANONYMOUS] in (401, 403)
        ):
            problems.append(f"{method} {path}: public route answers callers differently: {statuses}")
    return problems


@pytest.fixture
def client(app: Any) -> Any:
    """A client that reports a server error as HTTP 500 (so the audit lists it) instead of raising."""
    from fastapi.testclient import TestClient

    with TestClient(app, raise_server_exceptions=False) as c:
        yield c


@pytest.fixture
def world(client: Any, engine: Any, global_admin: str) -> World:
    return build_world(client, engine, global_admin)


def test_every_route_has_a_rule_and_every_rule_a_route(app: Any) -> None:
    routes = list(iter_routes(app))
    assert len(routes) >= 25, routes  # the enumeration really walks the included routers
    assert unruled_routes(app) == [], "routes without an access rule in service/access.py"
    assert stale_rules(app) == [], "rules in service/access.py for routes the app no longer serves"


def test_every_route_behaves_as_documented_for_every_caller(client: Any, app: Any, world: World) -> None:
    routes = list(iter_routes(app))
    problems = audit(client, world, routes, dict(POLICY))
    print(f"\naccess audit: {len(routes)} routes × {len(Caller)} callers, {len(problems)} mismatches")
    assert problems == []


def test_other_fleet_lists_do_not_contain_fleet_a_data(client: Any, world: World) -> None:
    """``scope="caller"`` routes answer fleet B, but with fleet B's data only."""
    trips_b = client.get("/v1/trips", headers=world.headers(Caller.MANAGER_B)).json()
    trips_a = client.get("/v1/trips", headers=world.headers(Caller.MANAGER)).json()
    assert [t["id"] for t in trips_a] == [world.trip_id]
    assert all(t["fleet_id"] == world.b.fleet_id for t in trips_b) and world.trip_id not in {t["id"] for t in trips_b}
    me_b = client.get("/v1/me", headers=world.headers(Caller.MANAGER_B)).json()
    assert me_b["fleet_id"] == world.b.fleet_id


def test_audit_detects_a_removed_or_changed_rule(client: Any, app: Any, world: World) -> None:
    """The audit is not vacuous: dropping a rule, or documenting a looser/stricter one, is reported."""
    key = ("GET", "/v1/trips/{trip_id}")
    without = {k: v for k, v in POLICY.items() if k != key}
    assert set(unruled_routes(app, without)) - set(unruled_routes(app)) == {key}
    assert audit(client, world, [key], without) == [f"GET {key[1]}: no access rule"]
    stricter = {**POLICY, key: AccessRule(Audience.USER, frozenset({Role.ADMIN}), "object")}
    problems = audit(client, world, [key], stricter)
    assert any("as manager: expected 403" in p for p in problems) and any("as analyst:" in p for p in problems)
    looser = {**POLICY, key: AccessRule(Audience.USER, POLICY[key].roles, "caller")}
    problems = audit(client, world, [key], looser)
    assert any("as manager_b: expected allow, got HTTP 404" in p for p in problems)
    public = {**POLICY, ("POST", "/v1/admin/fleets"): AccessRule(Audience.PUBLIC)}
    assert audit(client, world, [("POST", "/v1/admin/fleets")], public)


def test_docs_access_md_matches_the_policy() -> None:
    """``docs/access.md`` embeds the rendered policy table verbatim."""
    from pathlib import Path

    from service.access import policy_markdown

    doc = (Path(__file__).resolve().parents[2] / "docs" / "access.md").read_text()
    assert policy_markdown() in doc, "docs/access.md is stale: regenerate the table with service.access"
