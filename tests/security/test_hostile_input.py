"""No 5xx from client input (issue 17 item 2 and the minor item 7), on SQLite and PostgreSQL.

``test_every_route_survives_hostile_path_and_query_values`` enumerates every route of the application
itself (as ``service.access.iter_routes`` does, with each route's declared query parameters) and sends,
for every path and query parameter in turn, values a hostile client would: ids beyond 2^63−1, Unicode
digits, NUL bytes, negatives, empty strings, NaN/inf, very long strings — as the global admin and as a
fleet admin, so the handlers' own code runs. Nothing may answer 5xx. The targeted tests pin the answers
the issue names (422 naming the parameter, resolution by name, 404 for a NUL file name), NaN and NUL in
bodies, bounded error echoes and the dashboard's security headers; hypothesis checks the parsers.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any
from urllib.parse import quote

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.errors import Unprocessable
from service.params import MAX_EPOCH_S, MAX_ID, is_ascii_digits, parse_id, parse_ref, parse_time
from tests.security.test_access import World, bodies, build_world, path_params, session_csv

HOSTILE: tuple[str, ...] = (
    "99999999999999999999",  # beyond 2^63-1
    str(2**63),  # just beyond
    str(MAX_ID),  # the largest id: a valid id that does not exist
    "-1",
    "0",
    "\u00b2",  # SUPERSCRIPT TWO: str.isdigit() is true, int() fails
    "\u0661\u0662",  # Arabic-Indic digits: int() accepts them, they are not ASCII
    "\uff11",  # FULLWIDTH DIGIT ONE
    "\x00",
    "a\x00b",
    "",
    "NaN",
    "inf",
    "-1e400",
    "1e308",
    "x" * 5000,
    "../../etc/passwd",
    "\U0001f69a",
    "1,\x00,99999999999999999999",
)


def _routes(app: Any) -> Iterator[tuple[str, str, list[str], list[str]]]:
    """``(method, path template, path parameter names, query parameter names)`` of every route."""

    def walk(routes: Any) -> Iterator[Any]:
        for r in routes:
            if hasattr(r, "effective_route_contexts"):
                yield from r.effective_route_contexts()
            elif hasattr(r, "routes") and not hasattr(r, "methods"):
                yield from walk(r.routes)
            else:
                yield r  # an APIRoute, or a plain Starlette route (docs) without parameters

    def params(dependant: Any, kind: str) -> list[str]:
        if dependant is None:
            return []
        names = [p.alias for p in getattr(dependant, kind)]
        for sub in dependant.dependencies:
            names += [n for n in params(sub, kind) if n not in names]
        return names

    seen = set()
    for ctx in walk(app.routes):
        dep = getattr(ctx, "dependant", None)
        path_names, query_names = params(dep, "path_params"), params(dep, "query_params")
        for m in sorted(ctx.methods or ()):
            if m != "HEAD" and (m, ctx.path) not in seen:
                seen.add((m, ctx.path))
                yield m, ctx.path, path_names, query_names


def _url(path: str, values: dict[str, str]) -> str:
    for k, v in values.items():
        path = path.replace("{" + k + "}", quote(v, safe=""))
    return path


def test_the_probe_sees_every_route_and_its_query_parameters(app: Any) -> None:
    routes = {(m, p): (pp, qp) for m, p, pp, qp in _routes(app)}
    from service.access import iter_routes

    assert set(routes) == set(iter_routes(app))
    assert routes[("GET", "/v1/trips")][1] >= ["truck", "driver", "from", "to", "status", "limit", "offset"]
    assert routes[("GET", "/v1/trips/{trip_id}/samples")][0] == ["trip_id"]


def _send(client: Any, w: World, method: str, path: str, url: str, headers: dict[str, str]) -> Any:
    body = bodies(w).get((method, path))
    kwargs: dict[str, Any] = {"headers": headers, "follow_redirects": False}
    if (method, path) == ("POST", "/v1/sessions"):
        kwargs["headers"] = {**headers, "Content-Type": "text/csv"}
        kwargs["content"] = session_csv()
    elif method in ("POST", "PUT"):
        kwargs["json"] = body() if body else {}
    return client.request(method, url, **kwargs)


#: query values the probe keeps while it varies another parameter (required parameters)
BASE_QUERY: dict[tuple[str, str], dict[str, str]] = {("POST", "/v1/sessions"): {"driver": "{driver_id}"}}


def test_every_route_survives_hostile_path_and_query_values(app: Any, engine: Any, global_admin: str) -> None:
    from fastapi.testclient import TestClient

    client = TestClient(app, raise_server_exceptions=False)  # a 500 is a finding to list, not a crash
    w = build_world(client, engine, global_admin)
    callers = {"global_admin": {"Authorization": f"Bearer {global_admin}"}, "fleet_admin": w.a.h(w.a.admin)}
    failures: list[str] = []
    n = 0
    for method, path, path_names, query_names in _routes(client.app):
        if path == "/v1/ingest/packets":
            continue  # device route without path or query parameters (probed by tests/security/test_fuzz_decoder)
        base = path_params(w, path)
        probes: list[tuple[str, str, dict[str, str]]] = []
        for name in path_names:
            probes += [(f"path {name}={v!r:.40}", _url(path, {**base, name: v}), {}) for v in HOSTILE]
        for name in query_names:
            probes += [(f"query {name}={v!r:.40}", _url(path, base), {name: v}) for v in HOSTILE]
        fixed = {k: v.format(driver_id=w.a.driver_id) for k, v in BASE_QUERY.get((method, path), {}).items()}
        for label, url, query in probes:
            query = {**fixed, **query}
            if query:
                url += "?" + "&".join(f"{quote(k)}={quote(v, safe='')}" for k, v in query.items())
            for who, headers in callers.items():
                r = _send(client, w, method, path, url, headers)
                n += 1
                if r.status_code >= 500:
                    failures.append(f"{method} {path} {label} as {who}: {r.status_code} {r.text[:200]}")
    print(f"\nhostile probes: {n} requests, {len(failures)} answered 5xx")
    assert n > 1000
    assert failures == [], "\n".join(failures)


#: JSON values a hostile client puts in a body field (NaN and inf go out as the non-standard tokens)
HOSTILE_JSON: tuple[Any, ...] = (
    10**30,
    -(10**30),
    2**63,
    -1,
    0,
    1e308,
    float("nan"),
    float("inf"),
    "\x00",
    "a\x00b",
    "x" * 20_000,
    "\u00b2",
    True,
    None,
    [],
    {},
    [10**30],
    {"a": 10**30},
    [[[[[[[[[[[]]]]]]]]]]],
)


def test_every_json_body_survives_hostile_field_values(app: Any, engine: Any, global_admin: str) -> None:
    from fastapi.testclient import TestClient

    from service.simulations.schemas import SimulationRequest
    from tests.service.test_simulations_api import plant_fit

    client = TestClient(app, raise_server_exceptions=False)
    w = build_world(client, engine, global_admin)
    plant_fit(engine, w.a.fleet_id, w.a.driver_id, 300.0)  # so a what-if request gets past "fit first"
    valid = {k: f for k, f in bodies(w).items() if k[1] != "/v1/ingest/packets"}  # ingest: test_fuzz_decoder
    valid[("POST", "/v1/simulations")] = dict  # every field optional: probe each of the model's fields
    root = {"Authorization": f"Bearer {global_admin}", "Content-Type": "application/json"}
    fleet_admin = {**w.a.h(w.a.admin), "Content-Type": "application/json"}
    failures, n = [], 0
    for (method, path), make in valid.items():
        url = _url(path, path_params(w, path))
        fields = list(make()) or list(SimulationRequest.model_fields)
        for field in fields:
            for value in HOSTILE_JSON:
                body = {**make(), field: value}
                headers = root if path == "/v1/admin/fleets" else fleet_admin
                r = client.request(method, url, content=json.dumps(body, allow_nan=True), headers=headers)
                n += 1
                if r.status_code >= 500:
                    failures.append(f"{method} {path} {field}={value!r:.40}: {r.status_code} {r.text[:200]}")
    print(f"\nhostile bodies: {n} requests, {len(failures)} answered 5xx")
    assert n > 500
    assert failures == [], "\n".join(failures)


def test_ids_beyond_bigint_are_422_naming_the_parameter(client: Any, fleet: Any) -> None:
    h = fleet.h(fleet.manager)
    for url, name in [
        ("/v1/trips/99999999999999999999", "trip_id"),
        ("/v1/trips?offset=99999999999999999999", "offset"),
        ("/v1/trips?truck=99999999999999999999", "truck"),
        ("/v1/trips?driver=9223372036854775808", "driver"),
        ("/v1/drivers/99999999999999999999/report", "driver_id"),
        ("/v1/geofences/summary?drivers=1,99999999999999999999", "drivers"),
        (f"/v1/drivers/{fleet.driver_id}/report?compare_to=99999999999999999999", "compare_to"),
    ]:
        r = client.get(url, headers=h)
        assert r.status_code == 422, (url, r.text)
        assert name in r.json()["message"], (url, r.text)
    r = client.post("/v1/simulations", json={"drivers": [2**70]}, headers=fleet.h(fleet.analyst))
    assert r.status_code == 422 and "drivers[0]" in r.json()["message"], r.text


def test_unicode_digits_are_names_not_ids(client: Any, fleet: Any, global_admin: str) -> None:
    h = fleet.h(fleet.manager)
    for v in ("%C2%B2", "%D9%A1", "%EF%BC%91"):  # ², ١, １
        r = client.get(f"/v1/trips?truck={v}", headers=h)
        assert r.status_code == 404 and "not found" in r.json()["message"], r.text  # looked up as a registration
    r = client.get("/v1/admin/fleets/%C2%B2", headers={"Authorization": f"Bearer {global_admin}"})
    assert r.status_code == 404 and "not found" in r.json()["message"]
    r = client.get(f"/v1/admin/fleets/{fleet.fleet_id}", headers={"Authorization": f"Bearer {global_admin}"})
    assert r.status_code == 200 and r.json()["id"] == fleet.fleet_id


def test_dashboard_file_names_with_nul_are_404(client: Any) -> None:
    for name in ("%00.js", "app%00.js", "..%2Fapp.py", "%2E%2E", "a" * 300 + ".js"):
        r = client.get(f"/dashboard/static/{name}")
        assert r.status_code in (400, 404), (name, r.status_code)
    assert client.get("/dashboard/static/app.js").status_code == 200


def test_nan_and_inf_in_bodies_are_422_naming_the_field(client: Any, fleet: Any, engine: Any) -> None:
    h = {**fleet.h(fleet.admin), "Content-Type": "application/json"}
    for raw in ("NaN", "Infinity", "-Infinity"):
        body = f'{{"truck": "{fleet.truck_id}", "driver": "{fleet.driver_id}", "from_s": {raw}}}'
        r = client.post("/v1/admin/assignments", content=body, headers=h)
        assert r.status_code == 422 and "from_s" in r.json()["message"], r.text
    r = client.put("/v1/admin/trips/1/weighbridge", content='{"mass_kg": NaN}', headers=h)
    assert r.status_code == 422 and "mass_kg" in r.json()["message"], r.text
    r = client.post(
        "/v1/admin/trucks",
        content=f'{{"fleet": "{fleet.fleet_id}", "registration": "NAN-1", "spec": {{"mass_kg": NaN}}}}',
        headers=h,
    )
    assert r.status_code == 422 and "spec" in r.json()["message"], r.text
    r = client.post("/v1/simulations", content='{"rho1": NaN}', headers={**fleet.h(fleet.analyst), **h})
    assert r.status_code == 422 and "rho1" in r.json()["message"], r.text
    from tests.security.test_access import geofence_doc

    doc = json.dumps(geofence_doc("N")).replace("5.1008", "NaN", 1)
    assert "NaN" in doc
    r = client.post("/v1/geofences", content=doc, headers={**h, **fleet.h(fleet.analyst)})
    assert r.status_code == 422, r.text
    # nothing was written by the rejected requests
    listed = client.get(f"/v1/admin/fleets/{fleet.fleet_id}", headers=fleet.h(fleet.admin)).json()
    assert [t["registration"] for t in listed["trucks"]] == [fleet.registration]


@pytest.mark.parametrize("field", ["registration", "name"])
def test_nul_bytes_in_names_are_422_on_both_databases(client: Any, fleet: Any, field: str) -> None:
    h = fleet.h(fleet.admin)
    if field == "registration":
        r = client.post("/v1/admin/trucks", json={"fleet": str(fleet.fleet_id), "registration": "HW\x00X"}, headers=h)
    else:
        r = client.post("/v1/admin/drivers", json={"fleet": str(fleet.fleet_id), "name": "A\x00B"}, headers=h)
    assert r.status_code == 422, r.text
    msg = r.json()["message"]
    assert field in msg and "control characters" in msg and "2^63" not in msg, msg
    listed = client.get(f"/v1/admin/fleets/{fleet.fleet_id}", headers=h).json()
    assert len(listed["trucks"]) == 1 and len(listed["drivers"]) == 1  # nothing stored
    r = client.get("/v1/trips?truck=HW%00X", headers=h)
    assert r.status_code == 422 and "truck" in r.json()["message"]


def test_cli_and_service_callers_get_the_same_text_checks(engine: Any, fleet: Any) -> None:
    from service.admin import service as svc
    from service.db import session_scope

    with session_scope(engine) as s, pytest.raises(Unprocessable, match="registration: must not contain control"):
        svc.create_truck(s, fleet.fleet_id, "HW\x00Y")
    with session_scope(engine) as s, pytest.raises(Unprocessable, match="name: must not contain control"):
        svc.create_fleet(s, "bad\x00fleet")


def test_echoed_client_values_are_bounded(client: Any, fleet: Any) -> None:
    import time

    import numpy as np

    from tests.service.factories import make_packet

    huge = "s" * 1_000_000
    pkt = make_packet(0, time.time() - 600, np.random.default_rng(0), signals=("wheel_speed",), ignition_on=True)
    trip_id = client.post("/v1/ingest/packets", json=pkt, headers=fleet.dev).json()["trip_ids"][0]
    r = client.get(f"/v1/trips/{trip_id}/samples?signals={huge[:60_000]}", headers=fleet.h(fleet.manager))
    assert r.status_code == 422 and "signals" in r.json()["message"] and len(r.content) < 10_000, len(r.content)
    r = client.post(
        "/v1/ingest/packets",
        json={"seq": 1, "signals": {huge: {"t": [1.0], "v": [1.0]}}},
        headers=fleet.dev,
    )
    assert 400 <= r.status_code < 500 and len(r.content) < 10_000, (r.status_code, len(r.content))
    r = client.post("/v1/admin/fleets", json={"name": huge}, headers=fleet.h(fleet.admin))
    assert r.status_code in (403, 422) and len(r.content) < 10_000


def test_dashboard_responses_carry_security_headers(client: Any) -> None:
    for url in ("/dashboard", "/dashboard/static/app.js", "/dashboard/static/style.css", "/dashboard/static/x.js"):
        r = client.get(url)
        csp = r.headers.get("content-security-policy", "")
        assert "default-src 'self'" in csp and "frame-ancestors 'none'" in csp, (url, r.headers)
        assert r.headers.get("x-frame-options") == "DENY"
        assert r.headers.get("x-content-type-options") == "nosniff"
    assert client.get("/healthz").headers.get("x-content-type-options") == "nosniff"


# --- the parsers, by property ----------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(max_size=30), st.integers(min_value=-(2**70), max_value=2**70).map(str)))
def test_parse_ref_gives_an_id_in_range_or_a_name_or_a_422(text: str) -> None:
    try:
        out = parse_ref(text, "truck")
    except Unprocessable as exc:
        assert "truck" in exc.message
        return
    if isinstance(out, int):
        assert is_ascii_digits(text) and 1 <= out <= MAX_ID and out == int(text)
    else:
        assert not is_ascii_digits(text) and out == text.strip() and "\x00" not in out and out


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.integers(), st.text(alphabet="0123456789²١", max_size=25)))
def test_parse_id_accepts_exactly_the_ascii_ids_in_range(value: int | str) -> None:
    ok = (
        (isinstance(value, int) or is_ascii_digits(value)) and 1 <= int(value) <= MAX_ID
        if (isinstance(value, int) or is_ascii_digits(value))
        else False
    )
    if ok:
        assert parse_id(value, "id") == int(value)
    else:
        with pytest.raises(Unprocessable):
            parse_id(value, "id")


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(max_size=30)))
def test_parse_time_is_finite_and_in_range_or_a_422(text: str) -> None:
    try:
        t = parse_time(text, "from")
    except Unprocessable as exc:
        assert "'from'" in exc.message
        return
    assert t is None or (0.0 <= t <= MAX_EPOCH_S)
