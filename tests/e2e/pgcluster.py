"""A private PostgreSQL cluster for tests that stop or restart the server (the fault suite).

The machine's own cluster (127.0.0.1:5432) is shared by everyone on the machine and is never stopped or
restarted by a test. A test that needs to restart PostgreSQL asks for :func:`private_cluster`: a cluster
of its own, made with the Debian server binaries (``/usr/lib/postgresql/<version>/bin/initdb`` and
``pg_ctl``), with its own data directory, its own free loopback port and trust authentication, started,
restarted and stopped by the test, and removed afterwards — also when the test fails.

Running as root (as the test machines do), the binaries run as the ``postgres`` user through ``runuser``
because the server refuses to run as root. The data directory then cannot live under pytest's ``tmp_path``:
pytest keeps ``/tmp/pytest-of-root`` at mode 0700 (every pytest session on the machine re-imposes it at
start-up), so the ``postgres`` user could not reach it. It is made with :func:`tempfile.mkdtemp` in the
system temporary directory instead (``/tmp/haulwise-pgcluster-*``, mode 0700, owned by ``postgres``), with a
symlink ``<tmp_path>/pgcluster`` pointing at it and the server log copied to ``<tmp_path>/postgres.log`` at
the end. A cluster whose pytest process died without cleaning up (SIGKILL) is stopped and removed by the
next :func:`private_cluster` call on the machine; live clusters of other sessions are left alone.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import psutil
from sqlalchemy import create_engine, text
from sqlalchemy.pool import NullPool

PREFIX = "haulwise-pgcluster-"
OWNER_FILE = "owner"  # "<pid> <create_time>" of the pytest process that made the cluster
SERVER_USER = "postgres"


class ClusterUnavailable(RuntimeError):
    """The PostgreSQL server binaries are not installed (or cannot be run) on this machine."""


def server_bin_dir() -> Path:
    """The newest ``/usr/lib/postgresql/<version>/bin`` with ``initdb`` and ``pg_ctl``.

    ``$HAULWISE_TEST_PG_BIN`` names another directory to try first.
    """
    override = os.environ.get("HAULWISE_TEST_PG_BIN")
    candidates = [Path(override)] if override else []
    root = Path("/usr/lib/postgresql")
    if root.is_dir():
        versions = sorted((p for p in root.iterdir() if p.name.isdigit()), key=lambda p: int(p.name), reverse=True)
        candidates += [v / "bin" for v in versions]
    for c in candidates:
        if (c / "initdb").is_file() and (c / "pg_ctl").is_file():
            return c
    raise ClusterUnavailable(
        "no PostgreSQL server binaries (initdb, pg_ctl) under /usr/lib/postgresql/*/bin; "
        "install the postgresql package or set HAULWISE_TEST_PG_BIN"
    )


def _as_server_user(argv: list[str]) -> list[str]:
    """``argv`` run as the ``postgres`` user when we are root (the server refuses root), else as ourselves."""
    return ["runuser", "-u", SERVER_USER, "--", *argv] if os.geteuid() == 0 else argv


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _chown_to_server_user(path: Path) -> None:
    if os.geteuid() == 0:
        shutil.chown(path, SERVER_USER, SERVER_USER)


@dataclass
class PrivateCluster:
    """One private cluster: ``base`` holds ``data/`` and ``server.log``; the server listens on 127.0.0.1:``port``."""

    base: Path
    port: int
    bin_dir: Path
    restarts: int = 0

    @property
    def data_dir(self) -> Path:
        return self.base / "data"

    @property
    def log_path(self) -> Path:
        return self.base / "server.log"

    @property
    def admin_url(self) -> str:
        """SQLAlchemy URL of the cluster's ``postgres`` database as the ``postgres`` superuser (trust auth)."""
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/postgres"

    def _pg_ctl(self, *args: str, timeout_s: float = 120.0) -> None:
        argv = _as_server_user([str(self.bin_dir / "pg_ctl"), "-D", str(self.data_dir), *args])
        done = subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s, check=False)
        if done.returncode != 0:
            raise RuntimeError(
                f"pg_ctl {' '.join(args)} failed ({done.returncode}): {done.stderr.strip() or done.stdout.strip()}\n"
                f"server log {self.log_path}:\n{self.server_log_tail()}"
            )

    def server_log_tail(self, chars: int = 2000) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-chars:]
        except OSError:
            return "(no server log)"

    def initdb(self) -> None:
        """Create the data directory: trust auth, UTF-8, and the loopback port/socket of this cluster."""
        argv = _as_server_user(
            [
                str(self.bin_dir / "initdb"),
                "-D",
                str(self.data_dir),
                "-U",
                "postgres",
                "--auth=trust",
                "--encoding=UTF8",
                "--locale=C.UTF-8",
                "--no-sync",  # a test cluster: nothing to lose if the machine crashes during initdb
            ]
        )
        done = subprocess.run(argv, capture_output=True, text=True, timeout=180, check=False)
        if done.returncode != 0:
            raise RuntimeError(f"initdb failed ({done.returncode}): {done.stderr.strip() or done.stdout.strip()}")
        with open(self.data_dir / "postgresql.auto.conf", "a") as conf:
            conf.write(
                "# haulwise private test cluster\n"
                "listen_addresses = '127.0.0.1'\n"
                f"port = {self.port}\n"
                f"unix_socket_directories = '{self.base}'\n"
                "max_connections = 100\n"
                "shared_buffers = 64MB\n"
                "fsync = on\n"  # the fault suite audits durability across restarts: keep the real commit path
            )

    def ready(self) -> bool:
        """Whether the server accepts a connection and answers ``SELECT 1``."""
        try:
            eng = create_engine(
                self.admin_url, isolation_level="AUTOCOMMIT", poolclass=NullPool, connect_args={"connect_timeout": 2}
            )
            with eng.connect() as c:
                c.execute(text("SELECT 1"))
            eng.dispose()
            return True
        except Exception:  # noqa: BLE001 - any failure means not ready
            return False

    def start(self, timeout_s: float = 60.0) -> None:
        """Start the server and wait until it accepts connections."""
        self._pg_ctl("-l", str(self.log_path), "-w", "-t", str(int(timeout_s)), "start", timeout_s=timeout_s + 30)
        deadline = time.monotonic() + timeout_s
        while not self.ready():
            if time.monotonic() > deadline:
                raise RuntimeError(f"private PostgreSQL on port {self.port} not ready:\n{self.server_log_tail()}")
            time.sleep(0.2)

    def stop(self, mode: str = "fast") -> None:
        """Stop the server (``fast``: roll back open transactions, checkpoint; ``immediate``: no checkpoint)."""
        if (self.data_dir / "postmaster.pid").exists():
            self._pg_ctl("-m", mode, "-w", "-t", "60", "stop", timeout_s=90)

    def restart(self) -> float:
        """Stop (fast) and start the server again on the same port; seconds until it accepts connections."""
        t0 = time.monotonic()
        self.stop("fast")
        self.start()
        self.restarts += 1
        return time.monotonic() - t0


def _owner_alive(base: Path) -> bool:
    """Whether the pytest process recorded in ``base/owner`` is still running (same pid and start time)."""
    try:
        pid_s, created_s = (base / OWNER_FILE).read_text().split()
        return abs(psutil.Process(int(pid_s)).create_time() - float(created_s)) < 1.0
    except (OSError, ValueError, psutil.Error):
        return False


def _stop_and_remove(cluster: PrivateCluster) -> None:
    with contextlib.suppress(Exception):
        cluster.stop("immediate")
    shutil.rmtree(cluster.base, ignore_errors=True)


def reap_orphans(tmp_root: Path) -> list[Path]:
    """Stop and remove private clusters in ``tmp_root`` whose pytest process is gone; the ones removed."""
    reaped = []
    for base in sorted(tmp_root.glob(PREFIX + "*")):
        if not base.is_dir() or _owner_alive(base):
            continue
        if (base / OWNER_FILE).exists() or time.time() - base.stat().st_mtime > 3600:  # half-made: give it an hour
            with contextlib.suppress(Exception):
                _stop_and_remove(PrivateCluster(base, 0, server_bin_dir()))
            reaped.append(base)
    return reaped


@contextmanager
def private_cluster(tmp_path: Path) -> Iterator[PrivateCluster]:
    """A new private PostgreSQL cluster, started; stopped and removed on exit (also on error).

    ``tmp_path`` (the test's temporary directory) gets a ``pgcluster`` symlink to the cluster and, at the
    end, a copy of the server log (``postgres.log``).
    """
    bin_dir = server_bin_dir()
    tmp_root = Path(tempfile.gettempdir())
    reap_orphans(tmp_root)
    base = Path(tempfile.mkdtemp(prefix=PREFIX, dir=tmp_root))
    me = psutil.Process()
    (base / OWNER_FILE).write_text(f"{me.pid} {me.create_time()}\n")
    _chown_to_server_user(base)
    (tmp_path / "pgcluster").symlink_to(base)
    cluster = PrivateCluster(base, _free_port(), bin_dir)
    try:
        cluster.initdb()
        for attempt in range(3):  # the free port may be taken between choosing it and binding it
            try:
                cluster.start()
                break
            except RuntimeError:
                if attempt == 2:
                    raise
                cluster.port = _free_port()
                conf = cluster.data_dir / "postgresql.auto.conf"
                lines = [ln for ln in conf.read_text().splitlines() if not ln.startswith("port = ")]
                conf.write_text("\n".join([*lines, f"port = {cluster.port}", ""]))
        yield cluster
    finally:
        with contextlib.suppress(OSError):
            shutil.copyfile(cluster.log_path, tmp_path / "postgres.log")
        _stop_and_remove(cluster)
