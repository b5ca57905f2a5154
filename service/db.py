"""Database engine and sessions for SQLite (embedded default, WAL) and PostgreSQL (production).

SQLite is opened in WAL mode with ``synchronous=FULL`` (a commit survives power loss), foreign keys on
and a busy timeout. Read transactions are deferred (WAL readers never block the writer); writing
transactions — ingest, the worker, the CLI — start with ``BEGIN IMMEDIATE`` (an engine with the
``sqlite_immediate`` execution option, see :func:`writer`) so concurrent writers queue on the busy
timeout instead of failing on a read-to-write upgrade. That makes SQLite a single-writer database:
fine for one machine, while PostgreSQL serves any number of API replicas and workers.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import DisconnectionError, OperationalError, SQLAlchemyError
from sqlalchemy.orm import ORMExecuteState, Session, sessionmaker

from service.errors import HaulwiseError


def is_sqlite(url: str) -> bool:
    return url.startswith("sqlite")


def database_exists(url: str) -> bool:
    """Whether ``url`` names a database that exists, without creating one (a SQLite file is created by
    connecting to it; a server database is assumed to exist)."""
    if not is_sqlite(url):
        return True
    path = make_url(url).database
    return path in (None, "", ":memory:") or Path(path).exists()


def make_engine(url: str, *, pool_size: int = 8, sqlite_synchronous: str = "FULL") -> Engine:
    """Create an engine for ``url`` with the project's connection settings."""
    if is_sqlite(url):
        db_path = make_url(url).database
        if db_path and db_path != ":memory:":
            Path(db_path).parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(
            url, connect_args={"check_same_thread": False, "timeout": 60}, pool_size=pool_size, max_overflow=pool_size
        )

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn: Any, _rec: Any) -> None:
            dbapi_conn.isolation_level = None  # we issue BEGIN ourselves
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute(f"PRAGMA synchronous={sqlite_synchronous}")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute("PRAGMA busy_timeout=60000")
            cur.close()

        @event.listens_for(engine, "begin")
        def _sqlite_begin(conn: Any) -> None:
            immediate = conn.get_execution_options().get("sqlite_immediate", False)
            conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

        return engine
    engine = create_engine(url, pool_size=pool_size, max_overflow=pool_size)
    _ping_when_idle(engine)
    return engine


#: a pooled server connection idle for longer than this is pinged before use (see :func:`_ping_when_idle`)
PING_IDLE_S = 1.0


def _ping_when_idle(engine: Engine) -> None:
    """Pessimistic disconnect handling that costs nothing under load: a connection is pinged (``SELECT 1``)
    at checkout only when it has been idle in the pool for more than :data:`PING_IDLE_S`; a dead one is
    replaced by a fresh connection (``DisconnectionError``: the pool retries the checkout). This is
    SQLAlchemy's ``pool_pre_ping`` made conditional — a ping on every checkout was one round trip in
    every request. A server restart while a connection is in use still fails that statement, and the
    pool then discards its older connections (SQLAlchemy's disconnect handling)."""

    @event.listens_for(engine, "checkin")
    def _checkin(_dbapi_conn: Any, rec: Any) -> None:
        rec.info["haulwise.idle_since"] = time.monotonic()

    @event.listens_for(engine, "checkout")
    def _checkout(dbapi_conn: Any, rec: Any, _proxy: Any) -> None:
        idle_since = rec.info.get("haulwise.idle_since")
        if idle_since is None or time.monotonic() - idle_since <= PING_IDLE_S:
            return  # a new connection, or one in use a moment ago
        try:
            engine.dialect.do_ping(dbapi_conn)
            if not dbapi_conn.autocommit:
                dbapi_conn.rollback()  # the ping's implicit transaction
        except Exception as exc:
            raise DisconnectionError(f"stale pooled connection: {exc}") from exc


@lru_cache(maxsize=8)
def _cached_engine(url: str, pool_size: int, sqlite_synchronous: str) -> Engine:
    return make_engine(url, pool_size=pool_size, sqlite_synchronous=sqlite_synchronous)


def get_engine(url: str | None = None) -> Engine:
    """The process-wide engine for ``url`` (default: the configured database)."""
    from service.settings import get_settings

    s = get_settings()
    return _cached_engine(url or s.database_url, s.db_pool_size, s.sqlite_synchronous)


def ping(engine: Engine) -> None:
    """One round trip to the database (raises when it is unreachable)."""
    with engine.connect() as conn:
        conn.execute(text("SELECT 1"))


def writer(engine: Engine) -> Engine:
    """The same engine (and pool) whose transactions take SQLite's write lock up front."""
    return engine.execution_options(sqlite_immediate=True) if is_sqlite(str(engine.url)) else engine


def session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(bind=engine, expire_on_commit=False, autoflush=False)


class ReadOnlySession(Session):
    """A session of a read request (GET/HEAD): on PostgreSQL its statements run in autocommit mode — no
    ``BEGIN`` and ``ROLLBACK`` round trips around a request's one or two ``SELECT`` s (under PostgreSQL's
    default READ COMMITTED every statement takes its own snapshot anyway) — so it must not write, and any
    write through it raises instead of committing statement by statement."""


def _refuse_writes(session: Session, *_a: Any) -> None:
    if session.new or session.dirty or session.deleted:
        raise RuntimeError("a read request's session must not write (use a write session)")


def _refuse_dml(state: ORMExecuteState) -> None:
    if state.is_insert or state.is_update or state.is_delete:
        raise RuntimeError("a read request's session must not write (use a write session)")


event.listen(ReadOnlySession, "before_flush", _refuse_writes)
event.listen(ReadOnlySession, "do_orm_execute", _refuse_dml)


def read_session_factory(engine: Engine) -> sessionmaker[ReadOnlySession]:
    """Sessions of read requests: deferred transactions on SQLite (a WAL snapshot for the request),
    autocommit on PostgreSQL (see :class:`ReadOnlySession`)."""
    bind = engine if is_sqlite(str(engine.url)) else engine.execution_options(isolation_level="AUTOCOMMIT")
    return sessionmaker(bind=bind, class_=ReadOnlySession, expire_on_commit=False, autoflush=False)


def holds_transaction(session: Session) -> bool:
    """Whether closing ``session`` does I/O: it holds a connection in a database transaction (an
    autocommit read session never does; its close only returns the connection to the pool)."""
    if not session.in_transaction():
        return False
    return session.get_bind().get_execution_options().get("isolation_level") != "AUTOCOMMIT"


@contextmanager
def session_scope(engine: Engine, *, write: bool = True) -> Iterator[Session]:
    """A transaction: commits on success, rolls back on any exception (``write``: take the write lock)."""
    with session_factory(writer(engine) if write else engine)() as session:
        try:
            yield session
            session.commit()
        except BaseException:
            session.rollback()
            raise


class DatabaseNotReady(HaulwiseError):
    """The configured database is missing, unreachable or not migrated (the CLI says how to fix it)."""

    status, code = 503, "database_not_ready"


def database_source() -> str:
    """Where the configured database URL came from, for messages."""
    if os.environ.get("HAULWISE_DATABASE_URL"):
        return "HAULWISE_DATABASE_URL"
    return "the default; HAULWISE_DATABASE_URL is unset"


def _where(url: str) -> str:
    return url.split("@")[-1] if "@" in url else url.removeprefix("sqlite:///")


def _first_line(exc: BaseException) -> str:
    text = str(getattr(exc, "orig", None) or exc).strip() or type(exc).__name__
    return text.splitlines()[0][:300]


def open_migrated(url: str | None = None) -> Engine:
    """The engine of ``url`` (default: the configured database) after checking that the database exists
    and is at the migrations' head; never creates a SQLite file. :class:`DatabaseNotReady` otherwise,
    naming the database, where its URL came from and the fix (``haulwise db upgrade``)."""
    from service import migrate
    from service.settings import get_settings

    url = url or get_settings().database_url
    fix = "run `haulwise db upgrade` (or `make run`) in the repository, or set HAULWISE_DATABASE_URL"
    if not database_exists(url):
        raise DatabaseNotReady(f"no database at {_where(url)} ({database_source()}): {fix}")
    engine = get_engine(url)
    try:
        current = migrate.current_revision(engine)
    except SQLAlchemyError as exc:
        raise DatabaseNotReady(
            f"cannot open the database {_where(url)} ({database_source()}): {_first_line(exc)}; "
            "is the server running and the URL right?"
        ) from exc
    head = migrate.head_revision()
    if current != head:
        state = "not migrated" if current is None else f"at revision {current}, not {head}"
        raise DatabaseNotReady(
            f"the database {_where(url)} is {state} ({database_source()}): run `haulwise db upgrade`"
        )
    return engine


def explain_database_error(exc: BaseException) -> str | None:
    """One line for a database exception (a missing table → run ``haulwise db upgrade``), else None."""
    if not isinstance(exc, SQLAlchemyError):
        return None
    text = _first_line(exc)
    low = text.lower()
    if "no such table" in low or ("relation" in low and "does not exist" in low):
        return f"the database is not migrated ({text}): run `haulwise db upgrade`"
    if isinstance(exc, OperationalError):
        return f"database error: {text}; check HAULWISE_DATABASE_URL and that the server runs"
    return None
