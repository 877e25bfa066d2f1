"""The cloud repository process: Table I behind Zenoh, backed by SQLite.

Two layers:

* :class:`Repository` answers requests given as plain strings and bytes (no Zenoh): the
  agents' access requests and the observers' row reads.  It validates through
  :mod:`deploy.base.wire` and :class:`cloud.table.RowTable`, writes through
  :class:`cloud.store.RowStore`, logs every access and counts every rejection.
* :class:`Cloud` is the process's shell, one handler per input (an access request, a row
  query, the metrics tick); :func:`main` opens the sessions around it.  Zenoh's callbacks only
  enqueue into one :class:`deploy.base.inbox.Inbox`; one loop drains it, hands each input to
  its handler, commits the rows the batch accepted in one transaction (group commit) and only
  then sends the batch's replies, in arrival order: nothing is acknowledged, or served,
  before it is on disk.

Key space (see :mod:`deploy.base.wire`, ``p = prefix(fleet)``):

* subscriber ``{p}/cloud/req/*`` and publishers ``{p}/cloud/rep/{i}``: the agents' access
  channel, their one protocol with the cloud.  A ``RowRequest`` or ``RowUpload`` on ``req/i``
  is answered by a ``CloudReply`` on ``rep/i`` with the request's number, once its row is
  committed.  On ``req/i`` only rows i and i mod N + 1 are served (``ErrorReply("forbidden")``
  otherwise) and only row i is stored (``WriteAck(..., "key_mismatch")`` otherwise); junk
  (no request number to answer) is counted and logged.  With ``Settings.access_listen`` the
  channel is served on a second session, in router mode, listening there: the agents connect
  to it directly (with the deployment's credentials it checks theirs and enforces its own
  access control, docs/SECURITY.md); otherwise on the main session, through the router.  The
  reply publishers are declared with the fleet's ``zenoh.qos`` (:mod:`deploy.base.qos`).
* queryable ``{p}/cloud/row/*``, read-only, for observers: one reply per agent of the fleet
  whose row key intersects the query: the stored ``CloudRow``, or ``NoRow(i)``.  A query that
  names no agent of the fleet gets an ``ErrorReply("bad_agent")`` (reply_err).
* liveliness token ``{p}/alive/cloud/main``; metrics on ``{p}/metrics/cloud/main``.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from types import FrameType
from typing import Any, Final

import zenoh

from agent.core.row import CloudRow
from cloud.store import RowStore
from cloud.table import Reject, RowTable
from deploy.base import wire
from deploy.base.config import QosSection
from deploy.base.inbox import Inbox, Item
from deploy.base.qos import declare_publisher
from deploy.base.recording import Recording
from deploy.base.session import direct, open_session
from deploy.launch.router import router_config

ROLE: Final = "cloud"
NAME: Final = "main"
MAX_BATCH: Final = 64
"""Inputs handled per group commit at most."""
MAX_BACKLOG: Final = 4096
"""Inputs waiting in the inbox beyond which new ones are dropped (and counted)."""


@dataclass(frozen=True, slots=True)
class Settings:
    """What one cloud process serves.

    Attributes:
        fleet: fleet name; keys live under ``circumnav/<fleet>``.
        n: number of agents N (rows 1..N).
        db: SQLite file of the repository.
        ready_file: written (atomically) once serving, removed on a clean exit.
        metrics_period: interval between metrics publications [s].
        open_timeout: how long to retry opening the Zenoh session [s].
        durability: ``"process"`` (survive a SIGKILL) or ``"power"`` (fsync every write).
        run_dir: where the final counters go (``<run_dir>/metrics/cloud.json``) and the rerun
            recording part (``<run_dir>/rrd/cloud.rrd``, with ``recording_id``).
        access_listen: endpoints of the direct link for the agents' access channel (a second
            session, in router mode); empty: the channel goes through the router.
        mission: wall-clock time [s] of the mission's t = 0: rows of another mission found in
            ``db`` are archived before serving (:class:`~cloud.store.RowStore`); None: no check.
        secrets: the deployment's credentials folder (:mod:`deploy.base.security`): the direct
            link then checks the agents' credentials and enforces its access control; None:
            it checks nothing.
        qos: Zenoh's express / priority of the reply publishers (``zenoh.qos``).
    """

    fleet: str
    n: int
    db: Path
    ready_file: Path | None = None
    metrics_period: float = 1.0
    open_timeout: float = 10.0
    durability: str = "process"
    run_dir: Path | None = None
    recording_id: str | None = None
    access_listen: tuple[str, ...] = ()
    mission: float | None = None
    secrets: Path | None = None
    qos: QosSection = field(default_factory=QosSection)


@dataclass(frozen=True, slots=True)
class Reply:
    """A successful reply ``payload`` on key ``key``."""

    key: str
    payload: bytes


@dataclass(frozen=True, slots=True)
class ErrorOut:
    """An error reply (Zenoh ``reply_err``) whose payload is an encoded ``ErrorReply``."""

    payload: bytes


def _error(exc: wire.WireError) -> ErrorOut:
    return ErrorOut(wire.encode(wire.ErrorReply(exc.reason, exc.detail[: wire.STR_MAX])))


class Repository:
    """Request handling of the cloud on top of a :class:`RowTable` mirrored in a :class:`RowStore`.

    Args:
        p: key prefix of the fleet (:func:`deploy.base.wire.prefix`).
        table: the rows in memory; must hold what ``store`` holds.
        store: the durable copy; every accepted change is committed before the reply.
    """

    def __init__(self, p: str, table: RowTable, store: RowStore) -> None:
        self._p = p
        self._table = table
        self._store = store
        self._request_pattern = wire.request_key(p, "*")
        self._counts: Counter[str] = Counter()
        self._commit_max_s = 0.0
        self._pending: dict[int, CloudRow] = {}  # accepted, not yet committed (group commit)
        self._encoded: dict[int, bytes] = {}  # agent -> its stored row (or NoRow), encoded
        self._askers: dict[str, int] = {}  # access channel key req/i -> i, for i in 1..N
        self._batching = False
        self.keep_committed = False  # keep the committed rows for :meth:`take_committed`
        self._committed: list[CloudRow] = []

    def begin_batch(self) -> None:
        """Defer commits: rows accepted from now on are committed together by
        :meth:`commit`, which must run before any reply of the batch is sent."""
        self._batching = True

    def commit(self) -> None:
        """Commit every row accepted since :meth:`begin_batch` in one transaction."""
        self._batching = False
        if not self._pending:
            return
        start = time.perf_counter()
        rows = list(self._pending.values())
        self._store.put_many(rows)
        self._commit_max_s = max(self._commit_max_s, time.perf_counter() - start)
        self._pending.clear()
        if self.keep_committed:
            self._committed += rows

    def take_committed(self) -> list[CloudRow]:
        """The rows committed since the last call, in commit order (with ``keep_committed``)."""
        rows, self._committed = self._committed, []
        return rows

    def read(self, matches: Callable[[str], bool], reader: str | None) -> list[Reply] | ErrorOut:
        """Rows (or ``NoRow``) of every agent whose row key satisfies ``matches``."""
        who = self._who(reader)
        replies = []
        for agent in range(1, self._table.n + 1):
            key = wire.row_key(self._p, agent)
            if matches(key):
                replies.append(Reply(key, self._served(agent, who)))
        if not replies:
            exc = wire.WireError("bad_agent", f"no agent of 1..{self._table.n} matches")
            self._reject(who, None, None, exc.reason)
            return _error(exc)
        return replies

    def request(self, key: str, payload: bytes | None) -> tuple[int, bytes] | None:
        """A request on agent i's access channel (``key`` = ``req/i``): (i, the encoded
        ``CloudReply`` to publish on ``rep/i``), or None for junk (counted and logged; there is
        no request number to answer)."""
        try:
            asker = self._askers.get(key) or wire.agent_of_key(key, self._request_pattern)
            if asker <= self._table.n:
                self._askers.setdefault(key, asker)  # a fleet's keys only: N entries at most
            msg = wire.decode(payload if payload is not None else b"")
            if not isinstance(msg, wire.RowRequest | wire.RowUpload):
                raise wire.WireError("wrong_kind", f"{type(msg).__name__} is not a request")
        except wire.WireError as exc:
            self._reject("?", None, None, exc.reason)
            return None
        return asker, self._answer(asker, msg)

    def _answer(self, asker: int, msg: wire.RowRequest | wire.RowUpload) -> bytes:
        """The encoded ``CloudReply`` to agent ``asker``'s request ``msg``."""
        who = f"agent/{asker}"
        if asker > self._table.n:
            exc = wire.WireError("bad_agent", f"agent {asker} is not one of 1..{self._table.n}")
            self._reject(who, asker, None, exc.reason)
            refusal = wire.ErrorReply(exc.reason, exc.detail)
            return wire.encode(wire.CloudReply(msg.req, refusal))
        if isinstance(msg, wire.RowUpload):
            self._counts["acks"] += 1
            ack = wire.encode(self._store_row(asker, msg.row))
            return wire.encode_cloud_reply(msg.req, ack)
        neighbour = asker % self._table.n + 1
        if msg.agent not in (asker, neighbour):
            self._reject(who, msg.agent, None, "forbidden")
            detail = f"agent {asker} reads only rows {asker} and {neighbour}, not {msg.agent}"
            refusal = wire.ErrorReply("forbidden", detail)
            return wire.encode(wire.CloudReply(msg.req, refusal))
        return wire.encode_cloud_reply(msg.req, self._served(msg.agent, who))

    def counters(self) -> dict[str, wire.MetricValue]:
        """Counters of the table (``accepted``, ``duplicates``, ``rejected.<reason>``) merged
        with this layer's: ``reads`` (rows served), ``no_rows``, ``acks`` (``WriteAck``
        replies to uploads, any verdict), ``rejected.<wire reason>``, ``rejected.forbidden``,
        ``rejected.key_mismatch``; plus ``rows`` stored and ``commit_ms_max``, the slowest
        SQLite commit so far [ms]."""
        out: dict[str, wire.MetricValue] = {"reads": 0, "no_rows": 0, "acks": 0}
        out.update(self._table.counters())
        for name, count in self._counts.items():
            out[name] = int(out.get(name, 0)) + count
        out["rows"] = len(self._table.rows())
        out["commit_ms_max"] = round(self._commit_max_s * 1e3, 3)
        return out

    def _served(self, agent: int, who: str) -> bytes:
        """The stored row of ``agent`` (1..N) or ``NoRow``, encoded, counted and logged as
        read by ``who``.  Each row is encoded once, when first served after it was stored."""
        row = self._table.get(agent)
        if row is None:
            self._counts["no_rows"] += 1
            self._store.log_access(who, "read", agent, None, "no_row")
        else:
            self._counts["reads"] += 1
            self._store.log_access(who, "read", agent, row.tau, "row")
        data = self._encoded.get(agent)
        if data is None:
            data = self._encoded[agent] = wire.encode(wire.NoRow(agent) if row is None else row)
        return data

    def _store_row(self, agent: int, row: CloudRow) -> wire.WriteAck:
        who = f"agent/{agent}"
        if row.agent != agent:
            self._reject(who, row.agent, row.tau, "key_mismatch")
            return wire.WriteAck(row.agent, row.tau, False, "key_mismatch")
        verdict = self._table.apply(row)
        if isinstance(verdict, Reject):
            self._store.log_access(who, "reject", agent, row.tau, verdict.reason)
            return wire.WriteAck(agent, row.tau, False, verdict.reason)
        if verdict.changed:
            self._pending[agent] = row
            self._encoded.pop(agent, None)
            if not self._batching:
                self.commit()
        reason = "stored" if verdict.changed else "duplicate"
        self._store.log_access(who, "write", agent, row.tau, reason)
        return wire.WriteAck(agent, row.tau, True, reason)

    def _reject(self, who: str, agent: int | None, tau: float | None, reason: str) -> None:
        self._counts[f"rejected.{reason}"] += 1
        self._store.log_access(who, "reject", agent, tau, reason)

    def _who(self, reader: str | None) -> str:
        if reader is not None and reader.isascii() and reader.isdigit() and len(reader) <= 4:
            return f"agent/{int(reader)}"
        return "?"


# --------------------------------------------------------------------------- the shell


class ServiceTimes:
    """How long requests spend in the cloud: from the Zenoh callback that received one to its
    reply handed back to Zenoh (inbox, group commit, encoding) [s].  Per metrics window
    (p50, p99, max, reset by :meth:`snapshot`) and over the whole run (max)."""

    KEEP: Final = 100_000  # samples kept per window and per run (beyond: newest dropped)

    def __init__(self) -> None:
        self._window: list[float] = []
        self._run: list[float] = []
        self.count = 0
        self.max_total = 0.0

    def record(self, seconds: float) -> None:
        self.count += 1
        self.max_total = max(self.max_total, seconds)
        for kept in (self._window, self._run):
            if len(kept) < self.KEEP:
                kept.append(seconds)

    def snapshot(self) -> dict[str, wire.MetricValue]:
        """The window's p50, p99 and max [ms], the run's max and count; resets the window."""
        out = {**_quantiles_ms(self._window), "serve_max_total_ms": 1e3 * self.max_total}
        self._window = []
        return {**{k: round(v, 3) for k, v in out.items()}, "served": self.count}

    def summary(self) -> dict[str, float | int]:
        """The whole run's p50, p99 and max [ms] and count (for ``metrics/cloud.json``)."""
        out = {k: round(v, 3) for k, v in _quantiles_ms(self._run).items()}
        return {**out, "served": self.count}


def _quantiles_ms(samples: list[float]) -> dict[str, float]:
    w = sorted(samples)

    def ms(q: float) -> float:
        return 1e3 * w[min(len(w) - 1, int(q * len(w)))] if w else 0.0

    return {"serve_p50_ms": ms(0.5), "serve_p99_ms": ms(0.99), "serve_max_ms": ms(1.0)}


@dataclass(frozen=True, slots=True)
class Outputs:
    """Where the shell's messages go: ``reply(i, payload)`` publishes an encoded
    ``CloudReply`` on ``rep/i`` (False: Zenoh refused it); ``metrics(payload)`` publishes the
    encoded ``Metrics``."""

    reply: Callable[[int, bytes], bool]
    metrics: Callable[[bytes], None]


class Cloud:
    """The cloud's shell: the inbox's inputs into the :class:`Repository`, one handler each.

    Inputs are :class:`~deploy.base.inbox.Inbox` items of kind ``"request"`` (a Zenoh sample
    on ``cloud/req/i``, :meth:`on_request`) and ``"read"`` (a Zenoh query on ``cloud/row/*``,
    :meth:`on_read`); :meth:`on_tick` publishes the counters every ``metrics_period``; the
    inbox's stop request ends :meth:`run`.  Each turn serves one batch (:meth:`serve`).
    """

    def __init__(
        self,
        settings: Settings,
        repo: Repository,
        store: RowStore,
        inbox: Inbox,
        out: Outputs,
        rec: Recording | None = None,
    ) -> None:
        self._period = settings.metrics_period
        self._repo, self._store, self._inbox, self._out, self._rec = repo, store, inbox, out, rec
        self._handlers: dict[str, Callable[[Any, float], None]] = {
            "request": self.on_request,
            "read": self.on_read,
        }
        self._outbox: list[tuple[Callable[[], bool], float]] = []  # the batch's replies
        self._next_tick = time.monotonic()
        self.served = ServiceTimes()
        self.failed_replies = 0
        repo.keep_committed = rec is not None and rec.enabled

    def run(self) -> None:
        """Serve until the inbox's stop is requested."""
        while not self._inbox.stop:
            now = time.monotonic()
            if now >= self._next_tick:
                self.on_tick(now)
                continue
            self._inbox.wait(self._next_tick - now)
            self.serve(self._inbox.drain(MAX_BATCH))

    def serve(self, batch: list[Item]) -> None:
        """Hand each input of ``batch`` to its handler, commit the rows they accepted in one
        transaction, then send their replies in arrival order."""
        if not batch:
            return
        self._repo.begin_batch()
        for kind, item, arrived in batch:
            self._handlers[kind](item, arrived)
        self._repo.commit()  # before any reply: nothing is acknowledged before it is on disk
        outbox, self._outbox = self._outbox, []
        for send, arrived in outbox:
            if not send():
                self.failed_replies += 1
            self.served.record(time.perf_counter() - arrived)
        self.record()

    def on_request(self, sample: Any, arrived: float) -> None:
        """A ``RowRequest`` or ``RowUpload`` on agent i's access channel."""
        answer = self._repo.request(str(sample.key_expr), sample.payload.to_bytes())
        if answer is not None:  # junk has no request number to answer
            self._outbox.append((partial(self._out.reply, *answer), arrived))

    def on_read(self, query: Any, arrived: float) -> None:
        """A get on ``cloud/row/*`` (``reader=i`` names the reader in the access log)."""
        reader = query.parameters.get(wire.READER_PARAM)
        out = self._repo.read(query.key_expr.intersects, reader)
        self._outbox.append((partial(_answer_query, query, out), arrived))

    def on_tick(self, now: float) -> None:
        """Publish the counters, flush the access log, hand the committed rows over."""
        values = self._repo.counters()
        values.update(dropped=self._inbox.dropped, failed_replies=self.failed_replies)
        values.update(self.served.snapshot())
        self._store.flush()
        self._out.metrics(wire.encode(wire.Metrics(ROLE, NAME, time.time(), values)))
        self.record()
        self._next_tick = max(self._next_tick + self._period, now)

    def record(self) -> None:
        """The committed rows into the recording, stamped with their writer's mission time."""
        rows = self._repo.take_committed()
        if not rows or self._rec is None:
            return
        for row in rows:
            self._rec.series(row.tau, f"cloud/omega/{row.agent}", row.omega)
            note = f"agent {row.agent}: tau_next={row.tau_next:.3f}"
            self._rec.note(row.tau, "cloud/writes", note)
        self._rec.send_due(max(row.tau for row in rows))


def _answer_query(query: Any, out: list[Reply] | ErrorOut) -> bool:
    """Send ``out`` to ``query`` and finalise it; False when Zenoh refused."""
    with query:
        try:
            if isinstance(out, ErrorOut):
                query.reply_err(out.payload)
            else:
                for reply in out:
                    query.reply(reply.key, reply.payload)
        except zenoh.ZError:
            return False
    return True


def _write_ready(path: Path, info: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(info))
    os.replace(tmp, path)


def _archived_note(db: Path, store: RowStore) -> str:
    when = store.archived_mission
    if when is None:
        was = "an earlier mission (not recorded which)"
    else:
        stamp = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(when))
        was = f"the mission whose t = 0 was {stamp}"
    return (
        f"cloud: {db} held {store.archived} rows of {was}; they are kept in its rows_archive "
        "table and this mission starts with no rows"
    )


def main(conf: zenoh.Config, settings: Settings) -> int:
    """Serve the repository until SIGINT or SIGTERM; returns the exit status."""
    zenoh.init_log_from_env_or("error")
    p = wire.prefix(settings.fleet)
    if settings.ready_file is not None:
        settings.ready_file.unlink(missing_ok=True)
    inbox = Inbox(MAX_BACKLOG)

    def on_signal(signum: int, frame: FrameType | None) -> None:
        inbox.request_stop()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with RowStore(
            settings.db, durability=settings.durability, mission=settings.mission
        ) as store:
            if store.archived:
                print(_archived_note(settings.db, store), file=sys.stderr, flush=True)
            repo = Repository(p, RowTable(settings.n, store.load_all()), store)
            rec = Recording(settings.run_dir or Path("."), "cloud", settings.recording_id)
            service: dict[str, float | int] = {}  # the requests' service times, once served
            try:
                with contextlib.ExitStack() as sessions:
                    session = sessions.enter_context(open_session(conf, settings.open_timeout))
                    channel = session
                    if settings.access_listen:
                        link = _open_access(settings.access_listen, settings.secrets)
                        channel = sessions.enter_context(link)
                    service = _serve(session, channel, settings, repo, store, inbox, rec)
            finally:
                rec.close()
                _write_final(settings, {**repo.counters(), **service,
                                        "rows_archived": store.archived})
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if settings.ready_file is not None:
            settings.ready_file.unlink(missing_ok=True)
        inbox.close()
    return 0


def _write_final(settings: Settings, final: dict[str, Any]) -> None:
    if settings.run_dir is not None:
        out = settings.run_dir / "metrics"
        out.mkdir(parents=True, exist_ok=True)
        (out / "cloud.json").write_text(json.dumps(final, indent=1))


def _open_access(listen: tuple[str, ...], secrets: Path | None = None) -> zenoh.Session:
    """The direct link's session -- a router of its own listening on ``listen``, connected to
    nothing, that only the agents' access channel uses -- or a clear exit when it cannot
    listen there.  ``secrets``: secured as :func:`deploy.base.security.cloud_link_extras` says
    (the agents' passwords, the link's certificate, :func:`deploy.base.security.link_grants`)."""
    conf = router_config(listen)
    if secrets is not None:
        from deploy.base.security import load_cloud_link_extras

        try:
            extras = load_cloud_link_extras(secrets)
        except ValueError as exc:
            raise SystemExit(f"cloud: error: --access-listen with --secrets: {exc}") from None
        for key, value in extras.items():
            conf.insert_json5(key, json.dumps(value))
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise SystemExit(
            f"cloud: error: cannot listen for the agents' access channel at "
            f"{', '.join(listen)} (cloud.listen, --access-listen): {exc}"
        ) from None


def _serve(
    session: zenoh.Session,
    channel: zenoh.Session,
    settings: Settings,
    repo: Repository,
    store: RowStore,
    inbox: Inbox,
    rec: Recording,
) -> dict[str, float | int]:
    """Declare the cloud's Zenoh entities around a :class:`Cloud`, run it, undeclare them;
    the run's service times."""
    p, n = wire.prefix(settings.fleet), settings.n
    replies = [
        declare_publisher(channel, wire.reply_key(p, i), "access", settings.qos)
        for i in range(1, n + 1)
    ]

    def reply(asker: int, payload: bytes) -> bool:
        try:
            if asker <= n:
                replies[asker - 1].put(payload)
            else:  # an id outside the fleet (refused): no publisher declared for it
                channel.put(wire.reply_key(p, asker), payload)
        except zenoh.ZError:
            return False
        return True

    metrics = session.declare_publisher(wire.metrics_key(p, ROLE, NAME))
    cloud = Cloud(settings, repo, store, inbox, Outputs(reply, metrics.put), rec)
    inputs = [
        channel.declare_subscriber(wire.request_key(p, "*"), direct(inbox.sink("request"))),
        session.declare_queryable(wire.row_key(p, "*"), direct(inbox.sink("read")), complete=True),
    ]
    token = session.liveliness().declare_token(wire.alive_key(p, ROLE, NAME))
    if settings.ready_file is not None:
        info = {"pid": os.getpid(), "prefix": p, "rows": repo.counters()["rows"],
                "access": list(settings.access_listen)}
        _write_ready(settings.ready_file, info)
    cloud.run()
    _undeclare(inputs)
    cloud.serve(inbox.drain(MAX_BACKLOG))  # what arrived before the inputs were undeclared
    _undeclare([token, metrics, *replies])
    return cloud.served.summary()


def _undeclare(entities: Iterable[Any]) -> None:
    for entity in entities:
        entity.undeclare()
