"""Shared fixtures: real migrated databases (SQLite and PostgreSQL), the app, and factories.

Every test that asks for ``db_url`` (directly or through ``engine``/``client``) runs twice: on a SQLite
file and on the machine's PostgreSQL. Both databases are built by running the real Alembic
migrations once per session; each test starts from empty tables. PostgreSQL is never silently
skipped in CI: with ``CI`` set, an unreachable server fails the test.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import Engine, create_engine, text

from service import migrate
from service.db import make_engine
from service.models import Base
from tests import isolation

PG_ADMIN_URL = os.environ.get("HAULWISE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres")


def pytest_configure(config: pytest.Config) -> None:
    """Heavy tests marked ``isolated`` run in subprocesses; the run ends with its resource account."""
    isolation.configure(config)


def _pg_available() -> str | None:
    try:
        eng = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
        with eng.connect() as c:
            c.execute(text("SELECT 1"))
        eng.dispose()
        return None
    except Exception as exc:  # noqa: BLE001 - any failure means unavailable
        return f"{exc.__class__.__name__}: {exc}"


@pytest.fixture(scope="session")
def sqlite_url(tmp_path_factory: pytest.TempPathFactory) -> str:
    path: Path = tmp_path_factory.mktemp("db") / "haulwise-test.db"
    url = f"sqlite:///{path}"
    migrate.upgrade(url)
    return url


@pytest.fixture(scope="session")
def postgres_url() -> Iterator[str]:
    problem = _pg_available()
    if problem is not None:
        if os.environ.get("CI"):
            pytest.fail(f"PostgreSQL is required in CI but unreachable at {PG_ADMIN_URL}: {problem}")
        pytest.skip(f"PostgreSQL unreachable ({problem}); set up the server or run in CI")
    name = f"haulwise_test_{uuid.uuid4().hex[:10]}"
    admin = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    url = PG_ADMIN_URL.rsplit("/", 1)[0] + f"/{name}"
    migrate.upgrade(url)
    admin.dispose()
    yield url
    # a fresh connection, retried: the shared server may be briefly out of connections at the end of a run
    import time

    for attempt in range(30):
        admin = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
        try:
            with admin.connect() as c:
                c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
            break
        except Exception:  # noqa: BLE001 - server restarting: retry
            time.sleep(1 + attempt * 0.1)
        finally:
            admin.dispose()


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request: pytest.FixtureRequest) -> str:
    """A migrated database URL; the test runs once per backend."""
    return request.getfixturevalue("sqlite_url" if request.param == "sqlite" else "postgres_url")


def truncate_all(engine: Engine) -> None:
    tables = [t.name for t in reversed(Base.metadata.sorted_tables)]
    with engine.begin() as conn:
        if engine.dialect.name == "postgresql":
            conn.execute(text("TRUNCATE " + ", ".join(f'"{t}"' for t in tables) + " RESTART IDENTITY CASCADE"))
        else:
            for t in tables:
                conn.execute(text(f'DELETE FROM "{t}"'))


@pytest.fixture
def engine(db_url: str) -> Iterator[Engine]:
    eng = make_engine(db_url, pool_size=4)
    truncate_all(eng)
    yield eng
    eng.dispose()


@pytest.fixture
def settings(db_url: str, tmp_path: Path) -> Any:
    from service.settings import Settings

    return Settings(
        database_url=db_url,
        archive_dir=str(tmp_path / "archive"),
        log_json=False,
        rate_limit_packets_per_s=1000,
        rate_limit_burst=10000,
    )


@pytest.fixture
def env_settings(db_url: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Any]:
    """Process-wide settings (worker, CLI) pointing at the test database and a temporary archive."""
    from service.settings import get_settings

    monkeypatch.setenv("HAULWISE_DATABASE_URL", db_url)
    monkeypatch.setenv("HAULWISE_ARCHIVE_DIR", str(tmp_path / "archive"))
    monkeypatch.setenv("HAULWISE_PIPELINE_SETTLE_S", "0")
    get_settings.cache_clear()
    yield get_settings()
    get_settings.cache_clear()


@pytest.fixture
def app(settings: Any, engine: Engine) -> Iterator[Any]:
    from service.app import create_app

    application = create_app(settings)
    yield application
    application.state.engine.dispose()


@pytest.fixture
def client(app: Any) -> Iterator[Any]:
    from fastapi.testclient import TestClient

    with TestClient(app) as c:
        yield c


@dataclass
class FleetFixture:
    """A fleet with one truck, one driver (assigned since epoch 0), one device and tokens of each role."""

    fleet_id: int
    truck_id: int
    registration: str
    driver_id: int
    device_id: int
    device_key: str
    manager: str
    analyst: str
    admin: str

    def h(self, token: str) -> dict[str, str]:
        return {"Authorization": f"Bearer {token}"}

    @property
    def dev(self) -> dict[str, str]:
        return {"X-Device-Key": self.device_key}


def make_fleet(engine: Engine, name: str = "Acme Haulage", registration: str = "HW-01") -> FleetFixture:
    from service.admin import service as svc
    from service.db import session_scope

    with session_scope(engine) as s:
        f = svc.create_fleet(s, name)
        t = svc.create_truck(s, f.id, registration)
        d = svc.create_driver(s, f.id, f"Driver of {registration}")
        svc.assign_driver(s, t.id, d.id, 0.0)
        dev = svc.create_device(s, t.id)
        toks = {r: svc.create_token(s, f.id, r).secret for r in ("manager", "analyst", "admin")}
    return FleetFixture(
        f.id,
        t.id,
        registration,
        d.id,
        dev.id,
        dev.secret,
        toks["manager"],
        toks["analyst"],
        toks["admin"],
    )


@pytest.fixture
def fleet(engine: Engine) -> FleetFixture:
    return make_fleet(engine)


@pytest.fixture
def global_admin(engine: Engine) -> str:
    from service.admin import service as svc
    from service.db import session_scope

    with session_scope(engine) as s:
        return str(svc.create_token(s, None, "admin", "root").secret)


@contextmanager
def serve_in_thread(application: Any) -> Iterator[str]:
    """Serve ``application`` with uvicorn on a free loopback port in a thread; yields its base URL."""
    import socket
    import threading
    import time

    import uvicorn

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(application, host="127.0.0.1", port=port, log_level="warning"))
    th = threading.Thread(target=server.run, daemon=True)
    th.start()
    for _ in range(400):
        if server.started:
            break
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        th.join(timeout=10)


@pytest.fixture
def live_url(settings: Any, engine: Engine) -> Iterator[str]:
    """The app served by uvicorn on a free loopback port (for clients that need a real HTTP server)."""
    from service.app import create_app

    with serve_in_thread(create_app(settings)) as url:
        yield url
