"""Schemathesis against the app's own OpenAPI schema: every operation, every kind of caller.

Each generated request (valid and invalid path/query/body values) is sent in-process (ASGI) once per
caller — anonymous, device, manager, analyst, admin of the fleet that owns the fixture's objects, global
admin, and another fleet's admin — and must give no 5xx and a response that conforms to the documented
schema. Runs on both databases: ids beyond 2^63-1 overflow SQLite's driver and PostgreSQL's BIGINT in
different ways, and NUL bytes are stored by one and refused by the other.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from schemathesis.checks import content_type_conformance, not_a_server_error, response_schema_conformance

from service.db import make_engine
from tests.conftest import make_fleet, truncate_all
from tests.service.factories import make_packet

pytestmark = [pytest.mark.slow]

CALLERS: dict[str, dict[str, str]] = {}


def _raw_bytes(_ctx: Any, value: Any) -> bytes:
    """Bodies documented as ``string``/``binary`` (msgpack packets, CSV sessions) are sent as they are."""
    if isinstance(value, bytes):
        return value
    if isinstance(value, str):
        return value.encode("utf-8", "surrogatepass")
    import msgpack

    return msgpack.packb(value, use_bin_type=True)


schemathesis.serializer("application/msgpack", "text/csv")(_raw_bytes)


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def st_app(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    from fastapi.testclient import TestClient

    from service.admin import service as svc
    from service.app import create_app
    from service.db import session_scope
    from service.settings import Settings

    url = request.getfixturevalue("sqlite_url" if request.param == "sqlite" else "postgres_url")
    engine = make_engine(url, pool_size=2)
    truncate_all(engine)
    a = make_fleet(engine, "Schema fleet A", "ST-A")
    b = make_fleet(engine, "Schema fleet B", "ST-B")
    with session_scope(engine) as s:
        root = svc.create_token(s, None, "admin", "root").secret
    app = create_app(
        Settings(
            database_url=url,
            archive_dir=str(tmp_path_factory.mktemp("st-archive")),
            log_json=False,
            rate_limit_packets_per_s=10_000,
            rate_limit_burst=100_000,
        )
    )
    with TestClient(app) as c:  # one trip, so ids 1.. exist for the generated path parameters
        r = c.post(
            "/v1/ingest/packets",
            json=make_packet(
                0, time.time() - 3600, np.random.default_rng(0), signals=("wheel_speed",), ignition_on=True
            ),
            headers=a.dev,
        )
        assert r.status_code == 201, r.text
    CALLERS.update(
        {
            "anonymous": {},
            "device": a.dev,
            "manager": a.h(a.manager),
            "analyst": a.h(a.analyst),
            "admin": a.h(a.admin),
            "global_admin": {"Authorization": f"Bearer {root}"},
            "admin_b": b.h(b.admin),
        }
    )
    yield app
    app.state.engine.dispose()
    engine.dispose()


def operations(app: Any) -> list[Any]:
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    ops = []
    for result in schema.get_all_operations():
        ops.append(result.ok())  # a schema error for an operation raises here
    return ops


CHECKS = [not_a_server_error, response_schema_conformance, content_type_conformance]


def fuzz_operation(op: Any, max_examples: int) -> list[str]:
    """Run ``max_examples`` generated cases of ``op`` as every caller; the failures, as readable lines."""
    failures: list[str] = []

    @given(case=op.as_strategy())
    @settings(
        max_examples=max_examples,
        deadline=None,
        suppress_health_check=list(HealthCheck),
        derandomize=True,
        database=None,
        phases=[Phase.explicit, Phase.generate],
    )
    def run(case: Any) -> None:
        for name, headers in CALLERS.items():
            try:
                case.call_and_validate(headers={**(case.headers or {}), **headers}, checks=CHECKS)
            except (Exception, BaseExceptionGroup) as exc:  # noqa: BLE001 - collected, reported per operation
                inner = exc.exceptions[0] if isinstance(exc, BaseExceptionGroup) else exc
                title = (str(inner).strip().splitlines() or [repr(inner)])[0]
                failures.append(
                    f"{op.label} as {name}: {title}\n"
                    f"    {case.method} {case.formatted_path} query={case.query} body={case.body!r:.200}"
                )

    run()
    return failures


def test_no_server_errors_and_responses_match_the_schema(st_app: Any) -> None:
    ops = operations(st_app)
    assert len(ops) >= 25
    failures: list[str] = []
    for op in ops:
        failures += fuzz_operation(op, max_examples=6)
    print(f"\nschemathesis: {len(ops)} operations × {len(CALLERS)} callers, {len(failures)} failures")
    assert failures == [], "\n".join(dict.fromkeys(failures))
