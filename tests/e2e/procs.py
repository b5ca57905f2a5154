"""Multi-process harness: a fresh PostgreSQL database, ``haulwise serve`` and ``haulwise worker`` processes.

Used by the end-to-end tests (``tests/e2e``) and the fault-injection suite (``tests/faults``). Every
process runs the real console command on loopback with its own free port and its own log file; the
harness can SIGKILL and restart them. PostgreSQL restarts happen only on a private cluster the test
makes itself (:mod:`tests.e2e.pgcluster`), never on the machine's. Nothing here needs Docker: these are
the same services the ``docker-compose.yml`` stack runs, as local processes.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.pool import NullPool

from service import migrate
from tests.e2e.pgcluster import PrivateCluster

ROOT = Path(__file__).resolve().parents[2]
HAULWISE = str(ROOT / ".venv" / "bin" / "haulwise")
PYTHON = sys.executable
PG_ADMIN_URL = os.environ.get("HAULWISE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def pg_ready(admin_url: str = PG_ADMIN_URL) -> bool:
    """Whether the PostgreSQL server at ``admin_url`` answers ``SELECT 1``."""
    try:
        eng = create_engine(
            admin_url, isolation_level="AUTOCOMMIT", poolclass=NullPool, connect_args={"connect_timeout": 2}
        )
        with eng.connect() as c:
            c.execute(text("SELECT 1"))
        eng.dispose()
        return True
    except Exception:  # noqa: BLE001 - any failure means not ready
        return False


def wait_pg(admin_url: str = PG_ADMIN_URL, timeout_s: float = 60.0) -> None:
    """Block until the PostgreSQL server at ``admin_url`` accepts connections (after a restart)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pg_ready(admin_url):
            return
        time.sleep(0.3)
    raise RuntimeError(f"PostgreSQL at {admin_url} did not come back within {timeout_s:.0f} s")


def require_pg(admin_url: str = PG_ADMIN_URL) -> None:
    if not pg_ready(admin_url):
        if os.environ.get("CI"):
            pytest.fail(f"PostgreSQL is required in CI but unreachable at {admin_url}")
        pytest.skip("PostgreSQL unreachable; the multi-process tests need it")


@contextmanager
def fresh_database(admin_url: str = PG_ADMIN_URL) -> Iterator[str]:
    """A new, migrated database on the server of ``admin_url`` (dropped afterwards); yields its URL.

    The default is the machine's server, which no test may stop or restart; a test that restarts
    PostgreSQL passes the ``admin_url`` of its own :class:`tests.e2e.pgcluster.PrivateCluster`.
    """
    require_pg(admin_url)
    name = f"haulwise_mp_{uuid.uuid4().hex[:10]}"
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT", poolclass=NullPool)
    with admin.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    url = admin_url.rsplit("/", 1)[0] + f"/{name}"
    try:
        migrate.upgrade(url)
        yield url
    finally:
        wait_pg(admin_url)
        with admin.connect() as c:
            c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


def restart_postgres(cluster: PrivateCluster) -> float:
    """Restart the test's own private cluster and wait until it accepts connections; seconds taken.

    Only a :class:`~tests.e2e.pgcluster.PrivateCluster` can be restarted: the machine's cluster is shared
    and never stopped or restarted by a test.
    """
    if not isinstance(cluster, PrivateCluster):
        raise TypeError("restart_postgres restarts a PrivateCluster only, never the machine's PostgreSQL")
    took = cluster.restart()
    wait_pg(cluster.admin_url)
    return took


@dataclass
class Proc:
    """One service process (restartable); ``argv`` is run with ``env`` and logs to ``log_path``."""

    name: str
    argv: list[str]
    env: dict[str, str]
    log_path: Path
    port: int | None = None
    popen: subprocess.Popen[bytes] | None = None
    starts: int = 0
    kills: int = 0
    history: list[int] = field(default_factory=list)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def pid(self) -> int:
        assert self.popen is not None
        return self.popen.pid

    def start(self, wait_healthy: bool = True, timeout_s: float = 60.0) -> Proc:
        log = open(self.log_path, "ab")  # noqa: SIM115 - the child owns the handle
        self.popen = subprocess.Popen(
            self.argv, env=self.env, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, start_new_session=True
        )
        log.close()
        self.starts += 1
        self.history.append(self.popen.pid)
        if wait_healthy and self.port is not None:
            self.wait_healthy(timeout_s)
        return self

    def wait_healthy(self, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.popen is not None and self.popen.poll() is not None:
                raise RuntimeError(
                    f"{self.name} exited with {self.popen.returncode}; see {self.log_path}:\n"
                    + self.log_path.read_text()[-2000:]
                )
            try:
                if httpx.get(self.url + "/healthz", timeout=1.0).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        raise RuntimeError(f"{self.name} did not answer /healthz within {timeout_s:.0f} s")

    def kill(self) -> None:
        """SIGKILL the process (no clean shutdown) and reap it."""
        if self.popen is not None and self.popen.poll() is None:
            os.kill(self.popen.pid, signal.SIGKILL)
            self.popen.wait(timeout=30)
            self.kills += 1

    def stop(self) -> None:
        if self.popen is not None and self.popen.poll() is None:
            self.popen.terminate()
            try:
                self.popen.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.kill()


def service_env(db_url: str, archive_dir: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("HAULWISE_")}
    env.update(
        {
            "HAULWISE_DATABASE_URL": db_url,
            "HAULWISE_ARCHIVE_DIR": str(archive_dir),
            "HAULWISE_LOG_JSON": "true",
            "HAULWISE_LOG_LEVEL": "INFO",
            "PYTHONUNBUFFERED": "1",
        }
    )
    env.update(extra)
    return env


def api_proc(name: str, env: dict[str, str], logs: Path, port: int | None = None) -> Proc:
    port = port or free_port()
    return Proc(
        name, [HAULWISE, "serve", "--host", "127.0.0.1", "--port", str(port)], env, logs / f"{name}.log", port=port
    )


def worker_proc(name: str, env: dict[str, str], logs: Path, argv: list[str] | None = None) -> Proc:
    return Proc(name, argv or [HAULWISE, "worker", "--poll-s", "0.2"], env, logs / f"{name}.log")


@contextmanager
def running(*procs: Proc) -> Iterator[tuple[Proc, ...]]:
    """Start ``procs`` (APIs wait for /healthz) and stop every one of them afterwards."""
    try:
        for p in procs:
            p.start()
        yield procs
    finally:
        for p in procs:
            p.stop()
