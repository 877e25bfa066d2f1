"""The cloud repository process: a Zenoh storage of Table I backed by SQLite.

Two layers:

* :class:`Repository` answers requests given as plain strings and bytes (no Zenoh): reads of
  rows, acknowledged writes, unacknowledged puts. It validates through :mod:`deploy.base.wire` and
  :class:`cloud.table.RowTable`, writes through :class:`cloud.store.RowStore` *before* it
  builds the acknowledgement, logs every access and counts every rejection.
* :func:`main` is the Zenoh shell. The agents' access channel is served in Zenoh's own
  callback: no hand-off to a Python thread, whose wake-ups cost two thread switches per
  request (docs/RUNTIME.md). The queryables' and the puts' callbacks enqueue into a Python
  inbox that one loop drains, with a group commit per batch; it also publishes the counters
  every ``metrics_period`` and feeds the recording. One lock makes the two take turns with
  the repository (and its SQLite connection).

Key space (see :mod:`deploy.base.wire`, ``p = prefix(fleet)``):

* queryable ``{p}/cloud/row/*``: one reply per agent of the fleet whose row key intersects the
  query: the stored ``CloudRow``, or ``NoRow(i)``. A query that names no agent of the fleet
  gets an ``ErrorReply("bad_agent")``.
* queryable ``{p}/cloud/write/*``: the query payload is a ``CloudRow``; the reply is a
  ``WriteAck`` sent after the commit, or an ``ErrorReply`` (reply_err) for junk.
* subscriber ``{p}/cloud/row/*``: unacknowledged writes, same rules.
* subscriber ``{p}/cloud/req/*`` and publishers ``{p}/cloud/rep/{i}``: the agents' access
  channel.  A ``RowRequest`` or ``RowUpload`` on ``req/i`` is answered by a ``CloudReply`` on
  ``rep/i`` with the request's number, once its row is committed: the same rules, store
  and access log as the queryables, at one Zenoh message each way.  On ``req/i`` only rows i
  and i mod N + 1 are served (``ErrorReply("forbidden")`` otherwise).  With
  ``Settings.access_listen`` the channel is served on a second session, in router mode,
  listening there: the agents connect to it directly (no router hop; with the deployment's
  credentials it checks theirs and enforces its own access control, docs/SECURITY.md);
  otherwise on the main session, through the router.
* with ``Settings.fast_host`` (the fast path): the same channel as datagrams, each a
  ``FastRequest`` answered by a ``CloudReply`` datagram to its source, served in a thread of
  its own that blocks on the socket; the address is published on ``{p}/fast/cloud`` at start
  and once a second (:mod:`deploy.base.fastpath`).
* liveliness token ``{p}/alive/cloud/main``; metrics on ``{p}/metrics/cloud/main``.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any, Final

import zenoh

from agent.core.row import CloudRow
from cloud.store import RowStore
from cloud.table import Reject, RowTable
from deploy.base import fastpath, wire
from deploy.base.recording import Recording
from deploy.base.session import direct, open_session
from deploy.launch.router import router_config

ROLE: Final = "cloud"
NAME: Final = "main"
MAX_BATCH: Final = 64
"""Requests handled per group commit at most."""
MAX_BACKLOG: Final = 4096
"""Queries and puts waiting in the inbox beyond which new ones are dropped (and counted); the
access channel has no backlog of ours: its requests are served as Zenoh delivers them."""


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
        fast_host: with the fast path (``fastpath.enabled`` and ``fastpath.cloud``): the
            access channel is also served as datagrams on a UDP port bound there, advertised
            on ``{p}/fast/cloud`` (:mod:`deploy.base.fastpath`); None: Zenoh only.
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
    fast_host: str | None = None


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
        self._row_pattern = wire.row_key(p, "*")
        self._write_pattern = wire.write_key(p, "*")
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

    def write(self, key: str, payload: bytes | None) -> Reply | ErrorOut:
        """Acknowledged write of the row in ``payload`` on the concrete key ``key``."""
        decoded = self._decode(key, self._write_pattern, payload)
        if isinstance(decoded, wire.WireError):
            return _error(decoded)
        ack = self._store_row(*decoded)
        self._counts["acks"] += 1
        return Reply(key, wire.encode(ack))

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

    def datagram(self, payload: bytes) -> bytes | None:
        """A ``FastRequest`` datagram of the fast path (``fastpath.cloud``): the encoded
        ``CloudReply`` to send back to its source, by the rules of :meth:`request` for agent
        ``asker``'s channel; None for junk (counted and logged, as there)."""
        try:
            msg = wire.decode(payload, wire.FastRequest)
        except wire.WireError as exc:
            self._reject("?", None, None, exc.reason)
            return None
        self._counts["datagrams"] += 1
        return self._answer(msg.asker, msg.request)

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

    def put(self, key: str, payload: bytes | None) -> wire.WriteAck | None:
        """Unacknowledged write (a Zenoh put on a row key); ``payload`` None for a delete.

        Returns the verdict that an acknowledged write would have carried, or None for junk.
        """
        if payload is None:
            self._reject("?", None, None, "delete")
            return None
        decoded = self._decode(key, self._row_pattern, payload)
        if isinstance(decoded, wire.WireError):
            return None
        self._counts["puts"] += 1
        return self._store_row(*decoded)

    def counters(self) -> dict[str, wire.MetricValue]:
        """Counters of the table (``accepted``, ``duplicates``, ``rejected.<reason>``) merged
        with this layer's: ``reads`` (rows served), ``no_rows``, ``acks`` (WriteAck replies,
        any verdict), ``puts`` (well-formed rows received by put), ``rejected.<wire reason>``,
        ``rejected.key_mismatch``, ``rejected.delete``, ``datagrams`` (well-formed
        ``FastRequest`` datagrams of the fast path); plus ``rows`` stored and
        ``commit_ms_max``, the slowest SQLite commit so far [ms]."""
        out: dict[str, wire.MetricValue] = {
            "reads": 0, "no_rows": 0, "acks": 0, "puts": 0, "datagrams": 0}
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

    def _decode(
        self, key: str, pattern: str, payload: bytes | None
    ) -> tuple[int, CloudRow] | wire.WireError:
        """(agent of ``key``, row in ``payload``), or the WireError, counted and logged."""
        agent: int | None = None
        try:
            agent = wire.agent_of_key(key, pattern)
            return agent, wire.decode(payload if payload is not None else b"", CloudRow)
        except wire.WireError as exc:
            who = "?" if agent is None else f"agent/{agent}"
            self._reject(who, agent, None, exc.reason)
            return exc

    def _reject(self, who: str, agent: int | None, tau: float | None, reason: str) -> None:
        self._counts[f"rejected.{reason}"] += 1
        self._store.log_access(who, "reject", agent, tau, reason)

    def _who(self, reader: str | None) -> str:
        if reader is not None and reader.isascii() and reader.isdigit() and len(reader) <= 4:
            return f"agent/{int(reader)}"
        return "?"


# --------------------------------------------------------------------------- Zenoh shell

_STOP: Final = ("stop", None, 0.0)


class _Inbox:
    """The one queue that the queryables' and the puts' Zenoh callbacks and the signal
    handlers feed (``put`` is reentrant); each item carries the ``perf_counter`` instant it
    arrived."""

    def __init__(self) -> None:
        self.items: queue.SimpleQueue[tuple[str, Any, float]] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self.dropped = 0

    def put(self, item: tuple[str, Any, float]) -> None:
        self.items.put(item)

    def sink(self, kind: str) -> Callable[[Any], None]:
        def enqueue(item: Any) -> None:
            if self.items.qsize() < MAX_BACKLOG:
                self.put((kind, item, time.perf_counter()))
                return
            with self._lock:
                self.dropped += 1
            if isinstance(item, zenoh.Query):
                item.drop()

        return enqueue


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


def _send(query: zenoh.Query, out: list[Reply] | Reply | ErrorOut) -> bool:
    try:
        if isinstance(out, ErrorOut):
            query.reply_err(out.payload)
        else:
            for reply in out if isinstance(out, list) else [out]:
                query.reply(reply.key, reply.payload)
    except zenoh.ZError:
        return False
    return True


class _Datagrams:
    """The access channel as datagrams (``Settings.fast_host``): a thread blocks on a UDP
    socket and serves each ``FastRequest`` under the repository's ``lock``, replying to the
    datagram's source once the row is committed (:meth:`Repository.datagram`)."""

    POLL_S: Final = 0.2  # how soon the thread sees :meth:`close`

    def __init__(self, host: str, repo: Repository, lock: threading.Lock,
                 served: ServiceTimes) -> None:
        try:
            self.sock = fastpath.bind(host)
        except OSError as exc:
            raise SystemExit(f"cloud: error: cannot bind a UDP port on {host!r} for the fast "
                             f"path (fastpath.host): {exc}") from None
        self.sock.settimeout(self.POLL_S)
        self.address = fastpath.address_of(self.sock)
        self.advertiser: fastpath.Advertiser
        self._repo, self._lock, self._served = repo, lock, served
        self._done = threading.Event()
        self.send_errors = 0
        self._thread = threading.Thread(target=self._run, name="cloud-datagrams", daemon=True)
        self._thread.start()

    def advertise(self, put: Callable[[bytes], None]) -> None:
        self.advertiser = fastpath.Advertiser(put, self.address)
        self.advertiser.due(time.monotonic())

    def _run(self) -> None:
        recvfrom, sendto = self.sock.recvfrom, self.sock.sendto
        while not self._done.is_set():
            try:
                payload, source = recvfrom(fastpath.MAX_DATAGRAM)
            except TimeoutError:
                continue
            except OSError:  # closed
                return
            arrived = time.perf_counter()
            with self._lock:
                if self._done.is_set():
                    return
                reply = self._repo.datagram(payload)
                if reply is None:
                    continue
                try:
                    sendto(reply, source)
                except OSError:  # the agent's socket gone: it retries by its own policy
                    self.send_errors += 1
                self._served.record(time.perf_counter() - arrived)

    def close(self) -> None:
        """Stop serving (the thread ends within ``POLL_S``) and close the socket."""
        self._done.set()
        self._thread.join(2 * self.POLL_S + 1.0)
        self.sock.close()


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
    inbox = _Inbox()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        inbox.put(_STOP)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with RowStore(
            settings.db, durability=settings.durability, mission=settings.mission
        ) as store:
            if store.archived:
                print(_archived_note(settings.db, store), file=sys.stderr, flush=True)
            table = RowTable(settings.n, store.load_all())
            repo = Repository(p, table, store)
            rec = Recording(settings.run_dir or Path("."), "cloud", settings.recording_id)
            service: dict[str, float | int] = {}  # the requests' service times, once served
            try:
                with contextlib.ExitStack() as sessions:
                    session = sessions.enter_context(open_session(conf, settings.open_timeout))
                    channel = session
                    if settings.access_listen:
                        link = _open_access(settings.access_listen, settings.secrets)
                        channel = sessions.enter_context(link)
                    service = _serve(session, channel, p, settings, repo, store, inbox, rec)
            finally:
                rec.close()
                if settings.run_dir is not None:
                    out = settings.run_dir / "metrics"
                    out.mkdir(parents=True, exist_ok=True)
                    final = {**repo.counters(), **service, "rows_archived": store.archived}
                    (out / "cloud.json").write_text(json.dumps(final, indent=1))
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if settings.ready_file is not None:
            settings.ready_file.unlink(missing_ok=True)
    return 0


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
    p: str,
    settings: Settings,
    repo: Repository,
    store: RowStore,
    inbox: _Inbox,
    rec: Recording,
) -> dict[str, float | int]:
    row_pattern = wire.row_key(p, "*")
    write_pattern = wire.write_key(p, "*")
    lock = threading.Lock()  # the repository, its store and the service times: one at a time
    served = ServiceTimes()
    failed_replies = 0
    closed = False  # set, under the lock, once the access channel is undeclared
    repo.keep_committed = rec.enabled  # the loop hands the committed rows to the recording
    reply_to = [channel.declare_publisher(wire.reply_key(p, i)) for i in range(1, settings.n + 1)]

    def on_request(sample: zenoh.Sample) -> None:
        """The access channel, served in Zenoh's own callback: no hand-off to another thread,
        whose wake-ups cost two thread switches per request (docs/RUNTIME.md).  The reply is
        sent after the commit, so nothing is acknowledged (or served) before it is on disk."""
        arrived = time.perf_counter()
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        with lock:
            if closed:
                return
            answer = repo.request(key, payload)  # not batched: an accepted row is committed
            if answer is None:
                return
            asker, reply = answer
            if asker <= settings.n:
                reply_to[asker - 1].put(reply)
            else:  # an id outside the fleet: no publisher declared for it
                channel.put(wire.reply_key(p, asker), reply)
            served.record(time.perf_counter() - arrived)

    entities = [
        session.declare_queryable(row_pattern, direct(inbox.sink("read")), complete=True),
        session.declare_queryable(write_pattern, direct(inbox.sink("write")), complete=True),
        session.declare_subscriber(row_pattern, direct(inbox.sink("put"))),
    ]
    requests = channel.declare_subscriber(wire.request_key(p, "*"), direct(on_request))
    token = session.liveliness().declare_token(wire.alive_key(p, ROLE, NAME))
    publisher = session.declare_publisher(wire.metrics_key(p, ROLE, NAME))
    fast = None
    if settings.fast_host is not None:
        fast = _Datagrams(settings.fast_host, repo, lock, served)
        advertised = session.declare_publisher(wire.fast_cloud_key(p))
        entities.append(advertised)  # undeclared with the others
        fast.advertise(advertised.put)
    if settings.ready_file is not None:
        with lock:
            rows = repo.counters()["rows"]
        info = {
            "pid": os.getpid(),
            "prefix": p,
            "rows": rows,
            "access": list(settings.access_listen),
            "fast": None if fast is None else [fast.address.host, fast.address.port],
        }
        _write_ready(settings.ready_file, info)

    def record() -> None:  # the committed rows into the recording, off the serving paths
        with lock:
            rows = repo.take_committed()
        if not rows:
            return
        for row in rows:  # rows are stamped with their writer's mission time
            rec.series(row.tau, f"cloud/omega/{row.agent}", row.omega)
            rec.note(row.tau, "cloud/writes", f"agent {row.agent}: tau_next={row.tau_next:.3f}")
        rec.send_due(max(row.tau for row in rows))

    next_metrics = time.monotonic()
    stop = False
    while not stop:
        now = time.monotonic()
        wake = next_metrics if fast is None else min(next_metrics, fast.advertiser.due(now))
        if now >= next_metrics:
            with lock:
                values = repo.counters()
                fast_failed = 0 if fast is None else fast.send_errors
                values.update(dropped=inbox.dropped, failed_replies=failed_replies + fast_failed)
                values.update(served.snapshot())
                store.flush()
            publisher.put(wire.encode(wire.Metrics(ROLE, NAME, time.time(), values)))
            record()
            next_metrics = max(next_metrics + settings.metrics_period, now)
            continue
        # The queryables, the puts and the signals: wait for the first, take whatever else is
        # already waiting (up to MAX_BATCH), handle it all, commit the accepted rows in one
        # transaction, and only then reply, in arrival order (group commit).
        try:
            batch = [inbox.items.get(timeout=wake - now)]
        except queue.Empty:
            continue
        with contextlib.suppress(queue.Empty):
            while len(batch) < MAX_BATCH:
                batch.append(inbox.items.get_nowait())
        answers: list[tuple[zenoh.Query, list[Reply] | Reply | ErrorOut, float]] = []
        with lock:
            repo.begin_batch()
            try:
                for kind, item, arrived in batch:
                    if kind == "stop":
                        stop = True
                    elif kind == "put":
                        sample: zenoh.Sample = item
                        deleted = sample.kind == zenoh.SampleKind.DELETE
                        payload = None if deleted else sample.payload.to_bytes()
                        repo.put(str(sample.key_expr), payload)
                    elif kind == "read":
                        reader = item.parameters.get(wire.READER_PARAM)
                        out = repo.read(item.key_expr.intersects, reader)
                        answers.append((item, out, arrived))
                    else:
                        payload = item.payload.to_bytes() if item.payload is not None else None
                        answers.append((item, repo.write(str(item.key_expr), payload), arrived))
            finally:
                repo.commit()
        for query, out, arrived in answers:  # outside the lock: Zenoh's thread may wait on it
            with query:
                failed_replies += 0 if _send(query, out) else 1
            with lock:
                served.record(time.perf_counter() - arrived)
        if rec.enabled:
            record()
    requests.undeclare()
    if fast is not None:
        fast.close()
    with lock:  # a callback still running finishes first; none serves after this
        closed = True
    token.undeclare()
    publisher.undeclare()
    for entity in [*entities, *reply_to]:
        entity.undeclare()
    record()
    with lock:
        return served.summary()
