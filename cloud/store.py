"""Durable backend of the cloud repository: one SQLite file in WAL mode (docs/RUNTIME.md).

A row write returns only once committed: ``durability="process"`` (``synchronous=NORMAL``)
survives a SIGKILL of the cloud, ``"power"`` (``synchronous=FULL``) also a power cut.  The access
log is buffered and written by :meth:`RowStore.flush`, never on the way to an acknowledgement.

``tau`` is mission time, so opened with ``mission`` (wall-clock s of t = 0) the store keeps that
mission's rows and moves any other's to ``rows_archive``; nothing is deleted.  Every version of
the ring is kept in ``rings`` with its mission, and each row the ring it was written under.
Wall-clock columns (``written_at``, ``wall_time``) are in s since the Unix epoch.
"""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Final, Self

from agent.core.membership import Ring
from agent.core.row import CloudRow

_SCHEMA: Final = """
CREATE TABLE IF NOT EXISTS rows (
    agent INTEGER PRIMARY KEY, tau REAL NOT NULL, phi_x REAL NOT NULL, phi_y REAL NOT NULL,
    omega REAL NOT NULL, tau_next REAL NOT NULL, written_at REAL NOT NULL,
    ring INTEGER NOT NULL DEFAULT 0
);
CREATE TABLE IF NOT EXISTS access_log (
    id INTEGER PRIMARY KEY, wall_time REAL NOT NULL, who TEXT NOT NULL,
    what TEXT NOT NULL CHECK (what IN ('read', 'write', 'reject')),
    agent INTEGER, tau REAL, reason TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value REAL NOT NULL);
CREATE TABLE IF NOT EXISTS rows_archive (
    mission REAL, agent INTEGER NOT NULL, tau REAL NOT NULL, phi_x REAL NOT NULL,
    phi_y REAL NOT NULL, omega REAL NOT NULL, tau_next REAL NOT NULL, written_at REAL NOT NULL,
    ring INTEGER NOT NULL DEFAULT 0
);
CREATE TABLE IF NOT EXISTS rings (
    mission REAL, version INTEGER NOT NULL, members TEXT NOT NULL, written_at REAL NOT NULL
);
"""
PAGE_SIZE: Final = 1024
"""SQLite page size [bytes] of a new file (an existing file keeps its own)."""
LOG_BATCH: Final = 8192  # access log entries buffered before they are written
MISSION_TOLERANCE_S: Final = 1e-6
"""Two mission epochs [s] closer than this are the same mission (a float through argv)."""

_ROW_COLUMNS: Final = "agent, tau, phi_x, phi_y, omega, tau_next, ring"
_STORED_COLUMNS: Final = "agent, tau, phi_x, phi_y, omega, tau_next, written_at, ring"
_UPSERT: Final = f"INSERT OR REPLACE INTO rows ({_STORED_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?, ?, ?)"

_LOG_COLUMNS: Final = "wall_time, who, what, agent, tau, reason"

_LogEntry = tuple[float, str, str, int | None, float | None, str]


class RowStore:
    """Rows of Table I and the access log in the SQLite file ``path`` (created if missing).

    Use it from one thread at a time (any thread may); close it to flush the access log."""

    def __init__(
        self, path: str | Path, durability: str = "process", mission: float | None = None
    ) -> None:
        if durability not in ("process", "power"):
            raise ValueError(f"durability = {durability!r}: expected 'process' or 'power'")
        self._conn = sqlite3.connect(str(path), isolation_level=None, check_same_thread=False)
        self._log: list[_LogEntry] = []
        self.archived = 0
        """Rows moved to ``rows_archive`` on opening (another mission's)."""
        self.archived_mission: float | None = None
        """The mission those rows belonged to (None: not recorded)."""
        try:
            self._open(path, durability, mission)
        except BaseException:
            self._conn.close()  # and with it the file's exclusive lock
            raise

    def _open(self, path: str | Path, durability: str, mission: float | None) -> None:
        # small pages make a one-row commit small (a new file only)
        self._conn.execute(f"PRAGMA page_size={PAGE_SIZE}")
        mode = self._conn.execute("PRAGMA journal_mode=WAL").fetchone()[0]
        if mode != "wal":
            raise RuntimeError(f"{path}: SQLite refused WAL mode (got {mode!r})")
        sync = "NORMAL" if durability == "process" else "FULL"
        self._conn.execute(f"PRAGMA synchronous={sync}")
        # the cloud is the file's only user: no shared-memory locking per transaction
        self._conn.execute("PRAGMA locking_mode=EXCLUSIVE")
        self._conn.executescript(_SCHEMA)
        for table in ("rows", "rows_archive"):  # a file from before rows carried their ring
            columns = {c[1] for c in self._conn.execute(f"PRAGMA table_info({table})")}
            if "ring" not in columns:
                self._conn.execute(
                    f"ALTER TABLE {table} ADD COLUMN ring INTEGER NOT NULL DEFAULT 0"
                )
        if mission is not None:
            self._enter_mission(mission)

    def mission(self) -> float | None:
        """The mission [wall-clock s of its t = 0] the rows belong to, if recorded."""
        got = self._conn.execute("SELECT value FROM meta WHERE key = 'mission'").fetchone()
        return None if got is None else float(got[0])

    def _enter_mission(self, mission: float) -> None:
        stored = self.mission()
        if stored is not None and abs(stored - mission) < MISSION_TOLERANCE_S:
            return  # this mission's rows: a restart serves them
        with self._transaction():  # archive, clear, record
            n = self._conn.execute("SELECT COUNT(*) FROM rows").fetchone()[0]
            if n:
                self._conn.execute(
                    f"INSERT INTO rows_archive (mission, {_STORED_COLUMNS}) "
                    f"SELECT ?, {_STORED_COLUMNS} FROM rows",
                    (stored,),
                )
                self._conn.execute("DELETE FROM rows")
            self._conn.execute("INSERT OR REPLACE INTO meta VALUES ('mission', ?)", (mission,))
        self.archived, self.archived_mission = n, stored

    @contextmanager
    def _transaction(self) -> Iterator[None]:
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            yield
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise
        self._conn.execute("COMMIT")

    def archive(self) -> list[tuple[float | None, CloudRow]]:
        """Every archived row with the mission it belonged to."""
        cur = self._conn.execute(f"SELECT mission, {_ROW_COLUMNS} FROM rows_archive")
        return [(m, _row(values)) for m, *values in cur]

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def load_all(self) -> dict[int, CloudRow]:
        """Every stored row, keyed by agent."""
        cur = self._conn.execute(f"SELECT {_ROW_COLUMNS} FROM rows")
        return {values[0]: _row(values) for values in cur}

    def put(self, row: CloudRow) -> None:
        """Insert or overwrite the row of ``row.agent``; returns once it is committed."""
        self.put_many([row])

    def put_many(self, rows: list[CloudRow]) -> None:
        """Insert or overwrite several rows in one transaction (group commit), committed."""
        now = time.time()
        values = [(r.agent, r.tau, *r.phi_hat, r.omega, r.tau_next, now, r.ring) for r in rows]
        if len(values) == 1:  # one statement outside a transaction is a transaction
            self._conn.execute(_UPSERT, values[0])
            return
        with self._transaction():
            self._conn.executemany(_UPSERT, values)

    def load_ring(self) -> Ring | None:
        """The latest ring of this file's mission (None: none recorded)."""
        rings = self.rings()
        return rings[-1] if rings else None

    def rings(self) -> list[Ring]:
        """Every ring of this file's mission, oldest first."""
        cur = self._conn.execute(
            "SELECT version, members FROM rings WHERE mission IS ? ORDER BY version",
            (self.mission(),),
        )
        return [Ring(int(v), tuple(int(a) for a in m.split(",") if a)) for v, m in cur]

    def put_ring(self, ring: Ring) -> None:
        """Record ``ring`` for this file's mission; returns once it is committed."""
        members = ",".join(map(str, ring.members))
        self._conn.execute(
            "INSERT INTO rings (mission, version, members, written_at) VALUES (?, ?, ?, ?)",
            (self.mission(), ring.version, members, time.time()),
        )

    def log_access(
        self, who: str, what: str, agent: int | None, tau: float | None, reason: str
    ) -> None:
        """Record one access (``what``: read, write or reject) at the current wall time."""
        if what not in ("read", "write", "reject"):  # the CHECK would refuse the whole batch
            raise ValueError(f"access kind {what!r}: expected read, write or reject")
        self._log.append((time.time(), who, what, agent, tau, reason))
        if len(self._log) >= LOG_BATCH:
            self.flush()

    def flush(self) -> None:
        """Write the buffered access log entries."""
        if not self._log:
            return
        with self._transaction():
            self._conn.executemany(
                f"INSERT INTO access_log ({_LOG_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?)", self._log
            )
        self._log.clear()

    def access_log(self) -> list[_LogEntry]:
        """Every flushed access log entry ``(wall_time, who, what, agent, tau, reason)``."""
        return list(self._conn.execute(f"SELECT {_LOG_COLUMNS} FROM access_log ORDER BY id"))

    def close(self) -> None:
        """Flush the access log and close the file."""
        try:
            self.flush()
        finally:
            self._conn.close()


def _row(values: tuple[int, float, float, float, float, float, int]) -> CloudRow:
    agent, tau, px, py, omega, tau_next, ring = values
    return CloudRow(agent, tau, (px, py), omega, tau_next, ring)
