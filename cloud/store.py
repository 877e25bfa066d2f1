"""Durable backend of the cloud repository: one SQLite file.

Durability contract: :meth:`RowStore.put` returns only after its transaction is committed
in ``journal_mode=WAL``.  ``durability="process"`` (``synchronous=NORMAL``, the default): the
commit has been written to the WAL file, so an acknowledged row survives a SIGKILL of the cloud
process (the kernel holds the data) but not a power cut.  ``durability="power"``
(``synchronous=FULL``): the WAL is also fsync'ed before the acknowledgement, so it survives a
power cut too, at the price of an fsync per write (milliseconds, with stalls of 100 ms and more
on shared disks). Row writes are never deferred.  Access-log entries are buffered and written
by :meth:`RowStore.flush` (the service flushes once a second and on exit) or once ``log_batch``
of them wait, in a transaction of their own and never on the way to an acknowledgement, so a
crash may lose the last second of the log, never an acknowledged row.

Schema::

    rows(agent INTEGER PRIMARY KEY, tau, phi_x, phi_y, omega, tau_next, written_at)
    access_log(id INTEGER PRIMARY KEY, wall_time, who, what, agent, tau, reason)

``written_at`` and ``wall_time`` are wall-clock times [s since the Unix epoch]; the other
columns are those of :class:`agent.core.row.CloudRow`.
"""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path
from types import TracebackType
from typing import Final, Self

from agent.core.row import CloudRow

ACCESS_KINDS: Final = frozenset({"read", "write", "reject"})

_SCHEMA: Final = """
CREATE TABLE IF NOT EXISTS rows (
    agent INTEGER PRIMARY KEY,
    tau REAL NOT NULL,
    phi_x REAL NOT NULL,
    phi_y REAL NOT NULL,
    omega REAL NOT NULL,
    tau_next REAL NOT NULL,
    written_at REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS access_log (
    id INTEGER PRIMARY KEY,
    wall_time REAL NOT NULL,
    who TEXT NOT NULL,
    what TEXT NOT NULL CHECK (what IN ('read', 'write', 'reject')),
    agent INTEGER,
    tau REAL,
    reason TEXT NOT NULL
);
"""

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

    Use it from one thread (SQLite connections are thread-bound); close it, or use it as a
    context manager, to flush the access log.
    """

    def __init__(
        self, path: str | Path, log_batch: int = 8192, durability: str = "process"
    ) -> None:
        if durability not in ("process", "power"):
            raise ValueError(f"durability = {durability!r}: expected 'process' or 'power'")
        self._conn = sqlite3.connect(str(path), isolation_level=None)
        mode = self._conn.execute("PRAGMA journal_mode=WAL").fetchone()[0]
        if mode != "wal":
            raise RuntimeError(f"{path}: SQLite refused WAL mode (got {mode!r})")
        sync = "NORMAL" if durability == "process" else "FULL"
        self._conn.execute(f"PRAGMA synchronous={sync}")
        # the cloud is the file's only user: exclusive locking skips the shared-memory lock
        # dance on every transaction (about half the cost of a commit here)
        self._conn.execute("PRAGMA locking_mode=EXCLUSIVE")
        self._conn.executescript(_SCHEMA)
        self._log: list[_LogEntry] = []
        self._log_batch = log_batch

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def load_all(self) -> dict[int, CloudRow]:
        """Every stored row, keyed by agent."""
        cur = self._conn.execute("SELECT agent, tau, phi_x, phi_y, omega, tau_next FROM rows")
        return {a: CloudRow(a, tau, (px, py), om, tn) for a, tau, px, py, om, tn in cur}

    def put(self, row: CloudRow) -> None:
        """Insert or overwrite the row of ``row.agent``; returns once it is committed."""
        self.put_many([row])

    def put_many(self, rows: list[CloudRow]) -> None:
        """Insert or overwrite several rows in ONE transaction (group commit); returns once it
        is committed.  Used by the service for the requests that arrived together."""
        now = time.time()
        values = [(r.agent, r.tau, *r.phi_hat, r.omega, r.tau_next, now) for r in rows]
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            self._conn.executemany(_UPSERT, values)
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise
        self._conn.execute("COMMIT")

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
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            self._write_log()
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise
        self._conn.execute("COMMIT")
        self._log.clear()

    def access_log(self) -> list[tuple[float, str, str, int | None, float | None, str]]:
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

    def _write_log(self) -> None:
        if self._log:
            self._conn.executemany(_LOG, self._log)
