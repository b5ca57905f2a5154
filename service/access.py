"""The documented access policy of every HTTP route: who may call it, and how tenancy applies.

``POLICY`` maps ``(method, path template)`` to an :class:`AccessRule`. It is the single source of
truth for ``docs/access.md`` (rendered by :func:`policy_markdown`) and for the route/role audit in
``tests/security/test_access.py``, which enumerates every route of the application itself and checks
each one with every kind of caller against this table: a new endpoint without a rule fails the audit,
and so does a rule for a route that no longer exists, or a rule that does not match the behaviour.

Callers: *anonymous* (no credentials), a *device* (``X-Device-Key: hwd_…``), a user token
(``Authorization: Bearer hwt_…``) with role *manager*, *analyst* or *admin* of one fleet, and a
*global admin* (an admin token without a fleet). Expected outcomes, derived by :func:`expected`:

* ``public`` routes answer everyone alike (no credentials are looked at);
* ``device`` routes: a valid device key is allowed, anything else is 401;
* ``user`` routes: no or wrong kind of credential is 401; a token whose role is not in ``roles`` is
  403; the global admin is allowed; a same-fleet token with the role is allowed; another fleet's token
  with the role gets 404 when the route names a fleet's object (``scope="object"``: existence does not
  leak) and is allowed, but sees only its own fleet's data, when the route lists the caller's own
  fleet (``scope="caller"``);
* ``global_admin`` routes: only the global admin; other tokens 403, no credentials 401.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Literal

from service.models import Role

Scope = Literal["object", "caller", "none"]


class Audience(StrEnum):
    PUBLIC = "public"
    DEVICE = "device"
    USER = "user"
    GLOBAL_ADMIN = "global_admin"


class Caller(StrEnum):
    """The kinds of caller the audit tries on every route (``*_b`` = another fleet's credentials)."""

    ANONYMOUS = "anonymous"
    DEVICE = "device"
    MANAGER = "manager"
    ANALYST = "analyst"
    ADMIN = "admin"
    GLOBAL_ADMIN = "global_admin"
    DEVICE_B = "device_b"
    MANAGER_B = "manager_b"
    ANALYST_B = "analyst_b"
    ADMIN_B = "admin_b"


#: outcome of a request: "allow" (passed authentication and authorisation) or the HTTP status
Outcome = Literal["allow", 401, 403, 404]

ALL_ROLES = frozenset({Role.MANAGER, Role.ANALYST, Role.ADMIN})
ANALYSTS = frozenset({Role.ANALYST, Role.ADMIN})
ADMINS = frozenset({Role.ADMIN})


@dataclass(frozen=True)
class AccessRule:
    """Who may call a route.

    Parameters
    ----------
    audience
        ``public``, ``device``, ``user`` (token roles in ``roles``) or ``global_admin``.
    roles
        The token roles allowed (``user`` audience only).
    scope
        ``object``: the route names one fleet's object (path or body), another fleet's caller gets 404;
        ``caller``: the route answers for the caller's own fleet only; ``none``: not fleet data.
    note
        What the route is, for the documentation.
    """

    audience: Audience
    roles: frozenset[Role] = frozenset()
    scope: Scope = "none"
    note: str = ""

    def __post_init__(self) -> None:
        if self.audience == Audience.USER and not self.roles:
            raise ValueError(f"roles: a user rule needs at least one role, got {set(self.roles)!r}")
        if self.audience != Audience.USER and self.roles:
            raise ValueError(f"roles: only user rules list roles, got {set(self.roles)!r} for {self.audience}")
        if self.scope not in ("object", "caller", "none"):
            raise ValueError(f"scope: expected 'object', 'caller' or 'none', got {self.scope!r}")


def _public(note: str) -> AccessRule:
    return AccessRule(Audience.PUBLIC, note=note)


def _readers(scope: Scope, note: str) -> AccessRule:
    return AccessRule(Audience.USER, ALL_ROLES, scope, note)


def _analysts(scope: Scope, note: str) -> AccessRule:
    return AccessRule(Audience.USER, ANALYSTS, scope, note)


def _admins(scope: Scope, note: str) -> AccessRule:
    return AccessRule(Audience.USER, ADMINS, scope, note)


POLICY: Mapping[tuple[str, str], AccessRule] = {
    # operations and documentation
    ("GET", "/healthz"): _public("liveness"),
    ("GET", "/readyz"): _public("readiness: database reachable, migrations current"),
    ("GET", "/metrics"): _public("Prometheus metrics (restrict at the reverse proxy in production)"),
    ("GET", "/openapi.json"): _public("OpenAPI schema"),
    ("GET", "/docs"): _public("Swagger UI"),
    ("GET", "/docs/oauth2-redirect"): _public("Swagger UI helper"),
    ("GET", "/redoc"): _public("ReDoc"),
    ("GET", "/dashboard"): _public("dashboard HTML; the data comes from the API with the user's token"),
    ("GET", "/dashboard/"): _public("redirect to /dashboard"),
    ("GET", "/dashboard/static/{name}"): _public("dashboard static files"),
    ("GET", "/dashboard/static/vendor/{package}/{name}"): _public("dashboard vendored files (Leaflet)"),
    # loggers
    ("POST", "/v1/ingest/packets"): AccessRule(Audience.DEVICE, note="a logger's packets, for its own truck"),
    ("GET", "/v1/ingest/sequence"): AccessRule(Audience.DEVICE, note="the device's next free seq (replay, loggers)"),
    # reads of a fleet's data
    ("GET", "/v1/trips"): _readers("caller", "trips of the caller's fleet"),
    ("GET", "/v1/trips/{trip_id}"): _readers("object", "one trip"),
    ("GET", "/v1/trips/{trip_id}/samples"): _readers("object", "raw samples of a trip"),
    ("GET", "/v1/trips/{trip_id}/track"): _readers("object", "a trip downsampled for display (trip page)"),
    ("GET", "/v1/trips/{trip_id}/roads"): _readers("object", "the fleet map's roads around a trip (trip map fallback)"),
    ("GET", "/v1/trips/{trip_id}/results"): _readers("object", "pipeline results of a trip"),
    ("GET", "/v1/drivers/{driver_id}/report"): _readers("object", "driver report"),
    ("GET", "/v1/trucks/{truck_id}/report"): _readers("object", "truck report"),
    ("GET", "/v1/fleets/{fleet_id}/report"): _readers("object", "fleet report"),
    ("GET", "/v1/fleets/{fleet_id}/ranking"): _readers("object", "driver ranking of a fleet"),
    ("GET", "/v1/drivers/{driver_id}/charts/{name}.{fmt}"): _readers("object", "a driver report figure"),
    ("GET", "/v1/me"): _readers("caller", "the token's role and fleet"),
    # driver model (issue 8)
    ("POST", "/v1/sessions"): _analysts("object", "import a driving-simulator session of a driver"),
    ("GET", "/v1/sessions"): _readers("caller", "simulator sessions of the caller's fleet"),
    ("POST", "/v1/drivers/{driver_id}/fits"): _analysts("object", "queue a driver-model fit"),
    ("GET", "/v1/drivers/{driver_id}/fits"): _readers("object", "a driver's fits"),
    ("GET", "/v1/drivers/{driver_id}/fits/{fit_id}"): _readers("object", "a driver-model fit"),
    ("GET", "/v1/drivers/{driver_id}/fits/{fit_id}/charts/fit.png"): _readers("object", "a fit's chart"),
    # truck maps (issue 5)
    ("GET", "/v1/trucks/{truck_id}/maps"): _readers("object", "a truck's latest map and version history"),
    ("POST", "/v1/trucks/{truck_id}/maps/refit"): _analysts("object", "queue a refit of a truck's maps"),
    ("GET", "/v1/trucks/{truck_id}/maps/{version}"): _readers("object", "one map version"),
    ("GET", "/v1/trucks/{truck_id}/maps/{version}/charts/{name}.png"): _readers("object", "a map chart"),
    # geofences and roundabouts (issue 6)
    ("GET", "/v1/geofences"): _readers("caller", "the caller's fleet's geofences"),
    ("POST", "/v1/geofences"): _analysts("caller", "create a geofence in the caller's fleet (global admin: ?fleet=)"),
    ("GET", "/v1/geofences/summary"): _readers("caller", "Table 2-7 summary of the caller's fleet"),
    ("GET", "/v1/geofences/summary/chart.png"): _readers("caller", "chart of the caller's fleet's summary"),
    ("GET", "/v1/geofences/{geofence_id}"): _readers("object", "one geofence"),
    ("POST", "/v1/geofences/{geofence_id}/accept"): _analysts("object", "accept a proposed geofence"),
    ("GET", "/v1/geofences/{geofence_id}/crossings"): _readers("object", "crossing log of a geofence"),
    ("GET", "/v1/geofences/{geofence_id}/routes/{entry}/{exit}"): _readers("object", "per-route comparison"),
    ("GET", "/v1/geofences/{geofence_id}/routes/{entry}/{exit}/charts/{name}.png"): _readers("object", "a route chart"),
    # what-if simulations (issue 9)
    ("POST", "/v1/simulations"): _analysts("caller", "submit a what-if simulation for the caller's fleet"),
    ("GET", "/v1/simulations"): _readers("caller", "simulations of the caller's fleet"),
    ("GET", "/v1/simulations/{sim_id}"): _readers("object", "one simulation"),
    ("POST", "/v1/simulations/{sim_id}/cancel"): _analysts("object", "cancel a simulation"),
    # administration
    ("POST", "/v1/admin/fleets"): AccessRule(Audience.GLOBAL_ADMIN, note="create a fleet"),
    ("GET", "/v1/admin/fleets/{fleet}"): _admins("object", "a fleet with its trucks and drivers"),
    ("PATCH", "/v1/admin/fleets/{fleet}"): _admins("object", "set a fleet's time zone (IANA name, or null)"),
    ("POST", "/v1/admin/trucks"): _admins("object", "create a truck in a fleet"),
    ("POST", "/v1/admin/drivers"): _admins("object", "create a driver in a fleet"),
    ("POST", "/v1/admin/assignments"): _admins("object", "assign a driver to a truck"),
    ("POST", "/v1/admin/devices"): _admins("object", "register a logger (key shown once)"),
    ("POST", "/v1/admin/devices/{device_id}/revoke"): _admins("object", "revoke a device key"),
    ("POST", "/v1/admin/tokens"): _admins(
        "object", "create a user token (shown once); global tokens need a global admin"
    ),
    ("POST", "/v1/admin/tokens/{token_id}/revoke"): _admins("object", "revoke a user token"),
    ("PUT", "/v1/admin/trips/{trip_id}/weighbridge"): _admins("object", "record a trip's weighbridge mass"),
}

_ROLE_OF = {
    Caller.MANAGER: Role.MANAGER,
    Caller.ANALYST: Role.ANALYST,
    Caller.ADMIN: Role.ADMIN,
    Caller.MANAGER_B: Role.MANAGER,
    Caller.ANALYST_B: Role.ANALYST,
    Caller.ADMIN_B: Role.ADMIN,
}
_OTHER_FLEET = frozenset({Caller.DEVICE_B, Caller.MANAGER_B, Caller.ANALYST_B, Caller.ADMIN_B})


def expected(rule: AccessRule, caller: Caller) -> Outcome:
    """The documented outcome of ``caller`` on a route governed by ``rule`` (objects belong to fleet A)."""
    if rule.audience == Audience.PUBLIC:
        return "allow"
    if rule.audience == Audience.DEVICE:
        return "allow" if caller in (Caller.DEVICE, Caller.DEVICE_B) else 401
    if caller in (Caller.ANONYMOUS, Caller.DEVICE, Caller.DEVICE_B):
        return 401
    if rule.audience == Audience.GLOBAL_ADMIN:
        return "allow" if caller == Caller.GLOBAL_ADMIN else 403
    if caller == Caller.GLOBAL_ADMIN:
        return "allow"
    if _ROLE_OF[caller] not in rule.roles:
        return 403
    if caller in _OTHER_FLEET and rule.scope == "object":
        return 404
    return "allow"


def iter_routes(app: Any) -> Iterator[tuple[str, str]]:
    """Every ``(method, path template)`` the application serves (HEAD omitted), from the app itself.

    Walks plain Starlette routes and FastAPI's included routers, so routes registered without the
    OpenAPI schema (``include_in_schema=False``) are audited too.
    """

    def walk(routes: Iterable[Any]) -> Iterator[tuple[str, str]]:
        for r in routes:
            if hasattr(r, "effective_route_contexts"):
                yield from walk(r.effective_route_contexts())
            elif hasattr(r, "routes") and not hasattr(r, "methods"):
                yield from walk(r.routes)
            else:
                for m in sorted(getattr(r, "methods", None) or ()):
                    if m != "HEAD":
                        yield m, r.path

    seen: set[tuple[str, str]] = set()
    for key in walk(app.routes):
        if key not in seen:
            seen.add(key)
            yield key


def unruled_routes(app: Any, policy: Mapping[tuple[str, str], AccessRule] = POLICY) -> list[tuple[str, str]]:
    """Routes of ``app`` without a rule (each one is a hole in the documented policy)."""
    return [k for k in iter_routes(app) if k not in policy]


def stale_rules(app: Any, policy: Mapping[tuple[str, str], AccessRule] = POLICY) -> list[tuple[str, str]]:
    """Rules whose route the application no longer serves."""
    served = set(iter_routes(app))
    return [k for k in policy if k not in served]


def policy_markdown(policy: Mapping[tuple[str, str], AccessRule] = POLICY) -> str:
    """The policy as a markdown table (the body of ``docs/access.md``)."""
    callers = list(Caller)
    head = "| Method | Route | Who | Tenancy | " + " | ".join(c.value for c in callers) + " | What |"
    sep = "|" + "---|" * (len(callers) + 5)
    rows = [head, sep]
    for (method, path), rule in sorted(policy.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        who = rule.audience.value if rule.audience != Audience.USER else ", ".join(sorted(r.value for r in rule.roles))
        cells = ["✔" if (o := expected(rule, c)) == "allow" else str(o) for c in callers]
        rows.append(f"| {method} | `{path}` | {who} | {rule.scope} | " + " | ".join(cells) + f" | {rule.note} |")
    return "\n".join(rows) + "\n"
