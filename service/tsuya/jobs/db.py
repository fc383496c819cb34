"""The job table's two databases behind one small interface: SQLite in the storage folder
(the embedded default, one machine) and PostgreSQL (`database_url`, several machines).

SQL is written once with `?` placeholders and `NOW` for the database's clock in seconds
since the epoch (PostgreSQL: `now()`, the server's clock, the same for every host;
SQLite: the one machine's clock, read by SQLite); `Database.one/all/run` run a statement in
autocommit mode, `with db.tx() as t:` runs several in one transaction (SQLite: BEGIN
IMMEDIATE, so writers are serialised; PostgreSQL: READ COMMITTED with row locks, and
`t.lock(name)` for the few checks that must see every writer, such as the active-job
bound). Each thread has its own connection. A database that cannot be reached raises
`Unavailable` (HTTP 503), never a driver error.
"""

from __future__ import annotations

import logging
import re
import sqlite3
import threading
import zlib
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path
from typing import Any, Protocol

from ..errors import Unavailable
from ..settings import Settings

log = logging.getLogger("tsuya.db")
UNREACHABLE = "the job table cannot be reached now; retry later"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS assets (
  sha256 TEXT PRIMARY KEY, kind TEXT NOT NULL, ext TEXT NOT NULL, size BIGINT NOT NULL,
  entry TEXT, created DOUBLE PRECISION NOT NULL);
CREATE TABLE IF NOT EXISTS asset_owners (
  owner TEXT NOT NULL, sha256 TEXT NOT NULL, filename TEXT, size BIGINT NOT NULL,
  created DOUBLE PRECISION NOT NULL, last_used DOUBLE PRECISION NOT NULL,
  PRIMARY KEY (owner, sha256));
CREATE INDEX IF NOT EXISTS asset_owners_sha ON asset_owners(sha256);
CREATE TABLE IF NOT EXISTS jobs (
  seq {serial}, id TEXT UNIQUE NOT NULL, owner TEXT NOT NULL,
  state TEXT NOT NULL, name TEXT NOT NULL, spec TEXT NOT NULL, request_hash TEXT NOT NULL,
  idem_key TEXT, frames_total INTEGER NOT NULL, chunk_size INTEGER NOT NULL,
  animation TEXT, created DOUBLE PRECISION NOT NULL, started DOUBLE PRECISION,
  finished DOUBLE PRECISION, error TEXT, version BIGINT NOT NULL DEFAULT 0,
  chunks_total INTEGER NOT NULL, chunks_done INTEGER NOT NULL DEFAULT 0,
  frames_done INTEGER NOT NULL DEFAULT 0, retries INTEGER NOT NULL DEFAULT 0,
  render_s DOUBLE PRECISION NOT NULL DEFAULT 0);
CREATE UNIQUE INDEX IF NOT EXISTS jobs_idem ON jobs(owner, idem_key) WHERE idem_key IS NOT NULL;
CREATE INDEX IF NOT EXISTS jobs_state ON jobs(state);
CREATE INDEX IF NOT EXISTS jobs_owner ON jobs(owner, seq);
CREATE TABLE IF NOT EXISTS job_assets (
  job_id TEXT NOT NULL, sha256 TEXT NOT NULL, PRIMARY KEY (job_id, sha256));
CREATE INDEX IF NOT EXISTS job_assets_sha ON job_assets(sha256);
CREATE TABLE IF NOT EXISTS chunks (
  job_id TEXT NOT NULL, idx INTEGER NOT NULL, frames TEXT NOT NULL, nframes INTEGER NOT NULL,
  state TEXT NOT NULL, attempt INTEGER NOT NULL DEFAULT 1,
  failures INTEGER NOT NULL DEFAULT 0, lease_until DOUBLE PRECISION, worker TEXT,
  progress INTEGER NOT NULL DEFAULT 0, started DOUBLE PRECISION, finished DOUBLE PRECISION,
  seconds DOUBLE PRECISION, sent_at DOUBLE PRECISION, not_before DOUBLE PRECISION NOT NULL DEFAULT 0,
  error TEXT, PRIMARY KEY (job_id, idx));
CREATE INDEX IF NOT EXISTS chunks_state ON chunks(state, sent_at);
CREATE INDEX IF NOT EXISTS chunks_job_state ON chunks(job_id, state);
CREATE TABLE IF NOT EXISTS leaders (
  name TEXT PRIMARY KEY, holder TEXT NOT NULL, until DOUBLE PRECISION NOT NULL);
CREATE TABLE IF NOT EXISTS scenes (
  id TEXT PRIMARY KEY, owner TEXT NOT NULL, size BIGINT NOT NULL,
  created DOUBLE PRECISION NOT NULL, last_used DOUBLE PRECISION NOT NULL);
CREATE INDEX IF NOT EXISTS scenes_owner ON scenes(owner);
"""

_NOW = re.compile(r"\bNOW\b")

Row = dict[str, Any]  # a row as a mapping of column names to values
Args = Sequence[Any]  # a statement's `?` arguments
# sqlite3.Connection or psycopg.Connection: they share execute and close, not their types
Connection = Any


class Cursor(Protocol):
    """What a statement's cursor gives back, in both drivers."""

    @property
    def rowcount(self) -> int: ...
    def fetchone(self) -> Any: ...
    def fetchall(self) -> Sequence[Any]: ...


class Tx:
    """Statements on one connection (inside a transaction, or autocommit)."""

    def __init__(self, db: Database, conn: Connection):
        self.db, self.conn = db, conn

    def run(self, sql: str, args: Args = ()) -> int:
        """Execute; the number of rows changed."""
        return self.db._run(self.conn, sql, args).rowcount

    def one(self, sql: str, args: Args = ()) -> Row | None:
        r = self.db._run(self.conn, sql, args).fetchone()
        return None if r is None else dict(r)

    def row(self, sql: str, args: Args = ()) -> Row:
        """The row of a statement that always gives one (an aggregate, a SELECT of values,
        a row this transaction has just changed)."""
        r = self.one(sql, args)
        if r is None:
            raise LookupError(f"no row from {sql!r}")
        return r

    def all(self, sql: str, args: Args = ()) -> list[Row]:
        return [dict(r) for r in self.db._run(self.conn, sql, args).fetchall()]

    def many(self, sql: str, rows: Iterable[Args]) -> None:
        self.db._many(self.conn, sql, rows)

    def lock(self, name: str) -> None:
        """Serialise this transaction with every other that locks `name` (PostgreSQL; SQLite
        transactions are serialised already)."""
        self.db._lock(self.conn, name)

    def notify(self, job_id: str) -> None:
        """Tell listeners that a job changed, when this transaction commits."""
        self.db._notify(self.conn, job_id)


class Database(ABC):
    """Base: per-thread connections, `one/all/run` in autocommit, `tx()`. A database
    provides the hooks below: how to connect, run a statement (`?` placeholders, `NOW`)
    and a batch of them, lock a name and notify listeners inside a transaction, map its
    driver's connection errors to `Unavailable`, and open a transaction."""

    kind = "?"
    skip_locked = ""  # suffix of a SELECT that claims rows
    now_sql = ""  # what `NOW` stands for: the database's clock, seconds since the epoch

    def __init__(self) -> None:
        self._local = threading.local()

    @abstractmethod
    def _connect(self) -> Connection:
        """A new connection (autocommit; rows readable as mappings)."""

    @abstractmethod
    def _run(self, conn: Connection, sql: str, args: Args) -> Cursor:
        """Execute one statement on `conn`."""

    @abstractmethod
    def _many(self, conn: Connection, sql: str, rows: Iterable[Args]) -> None:
        """Execute one statement once per row of arguments."""

    @abstractmethod
    def _lock(self, conn: Connection, name: str) -> None:
        """Serialise the transaction on `conn` with every other that locks `name`."""

    @abstractmethod
    def _notify(self, conn: Connection, job_id: str) -> None:
        """Tell listeners that a job changed, when the transaction on `conn` commits."""

    @abstractmethod
    def _errors(self) -> AbstractContextManager[None]:
        """A context that turns the driver's cannot-reach errors into `Unavailable`."""

    @abstractmethod
    def tx(self) -> AbstractContextManager[Tx]:
        """`with db.tx() as t:` runs `t`'s statements in one transaction."""

    def _conn(self) -> Connection:
        c = getattr(self._local, "c", None)
        if c is None:
            c = self._local.c = self._connect()
        return c

    def _drop(self) -> None:
        c = getattr(self._local, "c", None)
        self._local.c = None
        if c is not None:
            try:
                c.close()
            except Exception:
                pass

    def run(self, sql: str, args: Args = ()) -> int:
        with self._errors():
            return Tx(self, self._conn()).run(sql, args)

    def one(self, sql: str, args: Args = ()) -> Row | None:
        with self._errors():
            return Tx(self, self._conn()).one(sql, args)

    def row(self, sql: str, args: Args = ()) -> Row:
        """The row of a statement that always gives one (see `Tx.row`)."""
        with self._errors():
            return Tx(self, self._conn()).row(sql, args)

    def all(self, sql: str, args: Args = ()) -> list[Row]:
        with self._errors():
            return Tx(self, self._conn()).all(sql, args)

    def ping(self) -> None:
        """Raises Unavailable when the database cannot answer."""
        self.one("SELECT 1 AS ok")

    def now(self) -> float:
        """The database's clock (seconds since the epoch): the one time leases, reaping and
        leadership are measured by."""
        return float(self.row("SELECT NOW AS now")["now"])

    def _sql(self, sql: str) -> str:
        return _NOW.sub(self.now_sql, sql) if "NOW" in sql else sql

    def close(self) -> None:
        self._drop()


class SqliteDatabase(Database):
    kind = "sqlite"
    now_sql = "((julianday('now') - 2440587.5) * 86400.0)"

    def __init__(self, path: Path):
        super().__init__()
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self._errors():
            self._conn().executescript(_SCHEMA.format(serial="INTEGER PRIMARY KEY AUTOINCREMENT"))

    def _connect(self) -> sqlite3.Connection:
        c = sqlite3.connect(self.path, timeout=60, isolation_level=None, check_same_thread=False)
        c.row_factory = sqlite3.Row
        c.execute("PRAGMA journal_mode=WAL")
        c.execute("PRAGMA synchronous=NORMAL")
        c.execute("PRAGMA busy_timeout=60000")
        return c

    def _run(self, conn: Connection, sql: str, args: Args) -> Cursor:
        return conn.execute(self._sql(sql), args)

    def _many(self, conn: Connection, sql: str, rows: Iterable[Args]) -> None:
        conn.executemany(self._sql(sql), rows)

    def _lock(self, conn: Connection, name: str) -> None:
        pass  # BEGIN IMMEDIATE serialises SQLite's writers already

    def _notify(self, conn: Connection, job_id: str) -> None:
        pass  # no listeners: the change feed polls SQLite

    @contextmanager
    def _errors(self) -> Iterator[None]:
        try:
            yield
        except sqlite3.OperationalError as e:
            if "locked" in str(e) or "unable to open" in str(e) or "disk I/O" in str(e):
                log.warning("SQLite: %s", e)
                raise Unavailable("database", UNREACHABLE) from None
            raise

    @contextmanager
    def tx(self) -> Iterator[Tx]:
        with self._errors():
            c = self._conn()
            c.execute("BEGIN IMMEDIATE")
            try:
                yield Tx(self, c)
            except BaseException:
                c.execute("ROLLBACK")
                raise
            c.execute("COMMIT")


_QMARK = re.compile(r"\?")


class PostgresDatabase(Database):
    kind = "postgresql"
    skip_locked = " FOR UPDATE SKIP LOCKED"
    now_sql = "CAST(EXTRACT(EPOCH FROM now()) AS DOUBLE PRECISION)"
    CHANNEL = "tsuya_jobs"

    def __init__(self, url: str, connect_timeout: float = 5.0):
        super().__init__()
        import psycopg  # noqa: F401 (fail here, at start, when the extra is missing)

        self.url = url
        self.connect_timeout = connect_timeout
        self._cache: dict[str, str] = {}
        with self.tx() as t:
            t.lock("schema")
            for stmt in _SCHEMA.format(serial="BIGSERIAL PRIMARY KEY").split(";"):
                if stmt.strip():
                    t.conn.execute(stmt)

    def connect(self, autocommit: bool = True) -> Connection:
        """A new connection of its own (the change feed LISTENs on one)."""
        import psycopg
        from psycopg.rows import dict_row

        try:
            return psycopg.connect(
                self.url,
                autocommit=autocommit,
                row_factory=dict_row,
                connect_timeout=max(1, int(self.connect_timeout)),
            )
        except psycopg.OperationalError as e:
            log.warning("cannot reach PostgreSQL: %s", _first_line(e))
            raise Unavailable("database", UNREACHABLE) from None

    def _connect(self) -> Connection:
        return self.connect()

    def _q(self, sql: str) -> str:
        out = self._cache.get(sql)
        if out is None:
            out = self._cache[sql] = _QMARK.sub("%s", self._sql(sql).replace("%", "%%"))
        return out

    def _run(self, conn: Connection, sql: str, args: Args) -> Cursor:
        return conn.execute(self._q(sql), tuple(args))

    def _many(self, conn: Connection, sql: str, rows: Iterable[Args]) -> None:
        with conn.cursor() as cur:
            cur.executemany(self._q(sql), list(rows))

    def _lock(self, conn: Connection, name: str) -> None:
        conn.execute("SELECT pg_advisory_xact_lock(%s)", (zlib.crc32(name.encode()),))

    def _notify(self, conn: Connection, job_id: str) -> None:
        conn.execute("SELECT pg_notify(%s, %s)", (self.CHANNEL, job_id))

    @contextmanager
    def _errors(self) -> Iterator[None]:
        import psycopg

        try:
            yield
        except (psycopg.OperationalError, psycopg.InterfaceError) as e:
            self._drop()  # the next call reconnects
            log.warning("PostgreSQL: %s", _first_line(e))
            raise Unavailable("database", UNREACHABLE) from None

    @contextmanager
    def tx(self) -> Iterator[Tx]:
        with self._errors():
            c = self._conn()
            with c.transaction():
                yield Tx(self, c)


def _first_line(e: Exception) -> str:
    s = str(e).strip().splitlines()
    return s[0] if s else type(e).__name__


def open_database(settings: Settings) -> Database:
    """The job table named by the settings: PostgreSQL at `database_url`, else SQLite."""
    if settings.database_url:
        return PostgresDatabase(settings.database_url)
    return SqliteDatabase(settings.db_path)


def is_integrity_error(e: BaseException) -> bool:
    """A unique-key violation, from either database."""
    if isinstance(e, sqlite3.IntegrityError):
        return True
    try:
        import psycopg
    except ImportError:
        return False
    return isinstance(e, psycopg.errors.UniqueViolation)
