"""Durable backend of the cloud repository: one SQLite file in WAL mode.

A row write returns only once committed: ``durability="process"`` (``synchronous=NORMAL``)
survives a SIGKILL of the cloud, ``"power"`` (``synchronous=FULL``, an fsync per write) also a
power cut.  Access-log entries are buffered and written by :meth:`RowStore.flush`, never on the
way to an acknowledgement: a crash may lose the last period of the log, never an acked row.

Missions: ``tau`` is mission time, so an earlier mission's rows would make every upload of a
new one stale.  Opened with ``mission`` (wall-clock time of t = 0), the store keeps that
mission's rows (a restarted cloud serves what it acked) and moves any other to
``rows_archive`` in the transaction that records the new mission; nothing is deleted.
Wall-clock columns (``written_at``, ``wall_time``) are in s since the Unix epoch.
"""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Final, Self

from agent.core.row import CloudRow

ACCESS_KINDS: Final = frozenset({"read", "write", "reject"})

_SCHEMA: Final = """
CREATE TABLE IF NOT EXISTS rows (
    agent INTEGER PRIMARY KEY, tau REAL NOT NULL, phi_x REAL NOT NULL, phi_y REAL NOT NULL,
    omega REAL NOT NULL, tau_next REAL NOT NULL, written_at REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS access_log (
    id INTEGER PRIMARY KEY, wall_time REAL NOT NULL, who TEXT NOT NULL,
    what TEXT NOT NULL CHECK (what IN ('read', 'write', 'reject')),
    agent INTEGER, tau REAL, reason TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value REAL NOT NULL);
CREATE TABLE IF NOT EXISTS rows_archive (
    mission REAL, agent INTEGER NOT NULL, tau REAL NOT NULL, phi_x REAL NOT NULL,
    phi_y REAL NOT NULL, omega REAL NOT NULL, tau_next REAL NOT NULL, written_at REAL NOT NULL
);
"""
PAGE_SIZE: Final = 1024
"""SQLite page size [bytes] of a new file (an existing file keeps its own)."""
MISSION_TOLERANCE_S: Final = 1e-6
"""Two mission epochs [s] closer than this are the same mission (a float through argv)."""

_UPSERT: Final = """
INSERT INTO rows (agent, tau, phi_x, phi_y, omega, tau_next, written_at)
VALUES (?, ?, ?, ?, ?, ?, ?)
ON CONFLICT (agent) DO UPDATE SET
    tau = excluded.tau, phi_x = excluded.phi_x, phi_y = excluded.phi_y,
    omega = excluded.omega, tau_next = excluded.tau_next, written_at = excluded.written_at
"""

_LOG: Final = (
    "INSERT INTO access_log (wall_time, who, what, agent, tau, reason) VALUES (?, ?, ?, ?, ?, ?)"
)

_LogEntry = tuple[float, str, str, int | None, float | None, str]


class RowStore:
    """Rows of Table I and the access log in the SQLite file ``path`` (created if missing).

    Use it from one thread at a time (any thread may); close it to flush the access log."""

    def __init__(
        self,
        path: str | Path,
        log_batch: int = 8192,
        durability: str = "process",
        mission: float | None = None,
    ) -> None:
        if durability not in ("process", "power"):
            raise ValueError(f"durability = {durability!r}: expected 'process' or 'power'")
        self._conn = sqlite3.connect(str(path), isolation_level=None, check_same_thread=False)
        self._log: list[_LogEntry] = []
        self._log_batch = log_batch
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
                    "INSERT INTO rows_archive SELECT ?, agent, tau, phi_x, phi_y, omega, "
                    "tau_next, written_at FROM rows",
                    (stored,),
                )
                self._conn.execute("DELETE FROM rows")
            self._conn.execute(
                "INSERT INTO meta (key, value) VALUES ('mission', ?) "
                "ON CONFLICT (key) DO UPDATE SET value = excluded.value",
                (mission,),
            )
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
        cur = self._conn.execute(
            "SELECT mission, agent, tau, phi_x, phi_y, omega, tau_next FROM rows_archive"
        )
        return [(m, CloudRow(a, t, (px, py), om, tn)) for m, a, t, px, py, om, tn in cur]

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def load_all(self) -> dict[int, CloudRow]:
        """Every stored row, keyed by agent."""
        cur = self._conn.execute("SELECT agent, tau, phi_x, phi_y, omega, tau_next FROM rows")
        return {a: CloudRow(a, tau, (px, py), om, tn) for a, tau, px, py, om, tn in cur}

    def put(self, row: CloudRow) -> None:
        """Insert or overwrite the row of ``row.agent``; returns once it is committed."""
        self.put_many([row])

    def put_many(self, rows: list[CloudRow]) -> None:
        """Insert or overwrite several rows in one transaction (group commit); returns once it
        is committed."""
        now = time.time()
        values = [(r.agent, r.tau, *r.phi_hat, r.omega, r.tau_next, now) for r in rows]
        if len(values) == 1:  # one statement outside a transaction is a transaction
            self._conn.execute(_UPSERT, values[0])
            return
        with self._transaction():
            self._conn.executemany(_UPSERT, values)

    def log_access(
        self, who: str, what: str, agent: int | None, tau: float | None, reason: str
    ) -> None:
        """Record one access (``what`` in :data:`ACCESS_KINDS`) at the current wall time."""
        if what not in ACCESS_KINDS:
            raise ValueError(f"access kind {what!r} not in {sorted(ACCESS_KINDS)}")
        self._log.append((time.time(), who, what, agent, tau, reason))
        if len(self._log) >= self._log_batch:
            self.flush()

    def flush(self) -> None:
        """Write the buffered access log entries."""
        if not self._log:
            return
        with self._transaction():
            self._conn.executemany(_LOG, self._log)
        self._log.clear()

    def access_log(self) -> list[_LogEntry]:
        """Every flushed access log entry ``(wall_time, who, what, agent, tau, reason)``."""
        cur = self._conn.execute(
            "SELECT wall_time, who, what, agent, tau, reason FROM access_log ORDER BY id"
        )
        return list(cur)

    def close(self) -> None:
        """Flush the access log and close the file."""
        try:
            self.flush()
        finally:
            self._conn.close()
