"""The cloud repository process: Table I behind Zenoh, backed by SQLite.

:class:`Repository` answers access requests and row reads given as strings and bytes (no
Zenoh); :class:`Cloud` is the shell.  Zenoh callbacks only enqueue; one loop drains the inbox,
commits the batch's accepted rows in one transaction (group commit) and only then sends the
batch's replies: nothing is acknowledged, or served, before it is on disk.
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Final

import zenoh

from agent.core.membership import Ring
from agent.core.row import CloudRow
from cloud.membership import Change, Membership, RingBook
from cloud.store import RowStore
from cloud.table import Reject, RowTable
from deploy.base import plausibility, wire
from deploy.base.config import QosSection
from deploy.base.inbox import Inbox, Item
from deploy.base.qos import declare_publisher
from deploy.base.recording import Recording, record_ring
from deploy.base.session import (
    direct,
    on_stop_signals,
    open_session,
    router_config,
    write_json,
    write_ready,
)

ROLE: Final = "cloud"
NAME: Final = "main"
MAX_BATCH: Final = 64  # inputs per group commit at most
MAX_BACKLOG: Final = 4096  # inputs waiting beyond which new ones are dropped (and counted)


@dataclass(frozen=True, slots=True)
class Settings:
    """What one cloud process serves: the options of ``python -m cloud`` (``mission`` is
    ``--epoch``)."""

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
    membership_grace_s: float | None = None  # membership.grace_s (None: the paper's fixed ring)
    max_skew_s: float = math.inf  # plausibility.max_skew_s: a row's τ ahead of the clock [s]
    omega_max: float = math.inf  # plausibility.omega_max(κ, α) [rad/s]


Replies = list[tuple[str, bytes]] | bytes
"""(key, payload) of each reply to a query, or the payload of one ``reply_err``."""

RowCheck = Callable[[CloudRow], plausibility.Refusal | None]


def row_check(settings: Settings) -> RowCheck:
    """The plausibility of an uploaded row (:func:`deploy.base.plausibility.row_refusal`)
    against the cloud's mission clock, wall clock − ``mission`` (no ``mission``: τ unchecked)."""
    epoch = settings.mission

    def check(row: CloudRow) -> plausibility.Refusal | None:
        now = None if epoch is None else time.time() - epoch
        return plausibility.row_refusal(row, now, settings.max_skew_s, settings.omega_max)

    return check


class Repository:
    """Request handling on a :class:`RowTable` (``p``: key prefix) mirrored in ``store``, where
    every accepted change is committed before the reply."""

    def __init__(
        self, p: str, table: RowTable, store: RowStore, check: RowCheck | None = None
    ) -> None:
        self._p, self._table, self._store = p, table, store
        self._check = check  # plausibility of an upload (None: none)
        self.refusals = plausibility.Refusals()
        self.rings = RingBook(table.n)  # the ring served beside the rows (set_ring)
        self._request_pattern = wire.request_key(p, "*")
        self._counts: Counter[str] = Counter()
        self._commit_max_s = 0.0
        self._pending: dict[int, CloudRow] = {}  # accepted, not yet committed (group commit)
        self._encoded: dict[int, bytes] = {}  # agent -> its row (or NoRow), encoded
        self._askers: dict[str, int] = {}  # key req/i -> i, for i in 1..N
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

    def read(self, matches: Callable[[str], bool], reader: str | None) -> Replies:
        """Rows (or ``NoRow``) of every agent whose row key satisfies ``matches``."""
        who = self._who(reader)
        keys = {agent: wire.row_key(self._p, agent) for agent in range(1, self._table.n + 1)}
        replies = [(key, self._served(a, who)) for a, key in keys.items() if matches(key)]
        if not replies:
            self._reject(who, None, None, "bad_agent")
            detail = f"no agent of 1..{self._table.n} matches"
            return wire.encode(wire.ErrorReply("bad_agent", detail))
        return replies

    def request(self, key: str, payload: bytes | None) -> tuple[int, bytes] | None:
        """A request on ``key`` = ``req/i``: (i, the encoded ``CloudReply`` for ``rep/i``), or
        None for junk (counted and logged)."""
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
        who, n, rings = f"agent/{asker}", self._table.n, self.rings
        if asker > n:
            reason, agent, detail = "bad_agent", asker, f"agent {asker} is not one of 1..{n}"
        elif isinstance(msg, wire.RowUpload):
            self._counts["acks"] += 1
            ack = wire.encode(self._store_row(asker, msg.row))
            return wire.encode_cloud_reply(msg.req, ack, rings.encoded)
        elif rings.readable(asker, msg.agent):
            return wire.encode_cloud_reply(msg.req, self._served(msg.agent, who), rings.encoded)
        else:
            reason, agent = "forbidden", msg.agent
            detail = f"agent {asker} reads only its own row and its neighbour's, not {msg.agent}"
        self._reject(who, agent, None, reason)
        return wire.encode(wire.CloudReply(msg.req, wire.ErrorReply(reason, detail), rings.state))

    def set_ring(self, ring: Ring) -> None:
        """Record ``ring`` in the store (committed) and serve it from now on."""
        self._store.put_ring(ring)
        self.rings.set(ring)
        self._counts["ring_changes"] += 1

    def counters(self) -> dict[str, wire.MetricValue]:
        """The table's counters merged with this layer's, ``rows`` stored and
        ``commit_ms_max``, the slowest SQLite commit so far [ms]."""
        out: dict[str, wire.MetricValue] = {"reads": 0, "no_rows": 0, "acks": 0}
        out.update(self._table.counters())
        for name, count in self._counts.items():
            out[name] = int(out.get(name, 0)) + count
        out["rows"] = len(self._table.rows())
        out["ring_version"], out["ring_live"] = self.rings.ring.version, self.rings.ring.n
        out["commit_ms_max"] = round(self._commit_max_s * 1e3, 3)
        return out

    def _served(self, agent: int, who: str) -> bytes:
        """The stored row of ``agent`` or ``NoRow``, encoded (once per stored row), counted and
        logged as read by ``who``."""
        row = self._table.get(agent)
        self._counts["no_rows" if row is None else "reads"] += 1
        tau, what = (None, "no_row") if row is None else (row.tau, "row")
        self._store.log_access(who, "read", agent, tau, what)
        if agent not in self._encoded:
            self._encoded[agent] = wire.encode(wire.NoRow(agent) if row is None else row)
        return self._encoded[agent]

    def _store_row(self, agent: int, row: CloudRow) -> wire.WriteAck:
        who = f"agent/{agent}"
        if row.agent != agent:
            self._reject(who, row.agent, row.tau, "key_mismatch")
            return wire.WriteAck(row.agent, row.tau, False, "key_mismatch")
        refusal = None if self._check is None else self._check(row)
        if refusal is not None:  # never stored: a row from the future cannot make later ones stale
            self._reject(who, agent, row.tau, refusal.reason)
            if (line := self.refusals.add(time.monotonic(), refusal)) is not None:
                print(f"cloud: {line}", file=sys.stderr, flush=True)
            return wire.WriteAck(agent, row.tau, False, refusal.reason)
        verdict = self._table.apply(row)
        if isinstance(verdict, Reject):  # counted by the table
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
    """Time from a request's Zenoh callback to its reply handed to Zenoh [s], per metrics
    window (reset by :meth:`snapshot`) and over the whole run."""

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
        out, self._window = _quantiles_ms(self._window), []
        return {**out, "serve_max_total_ms": round(1e3 * self.max_total, 3), "served": self.count}

    def summary(self) -> dict[str, float | int]:
        """The whole run's p50, p99 and max [ms] and count (for ``metrics/cloud.json``)."""
        return {**_quantiles_ms(self._run), "served": self.count}


def _quantiles_ms(samples: list[float]) -> dict[str, float]:
    """p50, p99 and max of ``samples`` [s], in ms (0 without samples)."""
    w = sorted(samples) or [0.0]
    at = {"serve_p50_ms": 0.5, "serve_p99_ms": 0.99, "serve_max_ms": 1.0}
    return {k: round(1e3 * w[min(len(w) - 1, int(q * len(w)))], 3) for k, q in at.items()}


@dataclass(frozen=True, slots=True)
class Outputs:
    """``reply(i, payload)`` publishes a ``CloudReply`` on ``rep/i`` (False: Zenoh refused);
    ``metrics(payload)`` publishes ``Metrics``."""

    reply: Callable[[int, bytes], bool]
    metrics: Callable[[bytes], None]
    ring: Callable[[bytes], None] = lambda payload: None
    """Publishes the ``RingState`` after a change of the ring."""


class Cloud:
    """The cloud's shell: inbox items ``"request"`` (a sample on ``req/i``) and ``"read"`` (a
    query on ``row/*``) into the :class:`Repository`, ``"alive"`` (an agent's liveliness
    token) into the :class:`Membership` and ``"ring"`` (a get on the ring), one batch per turn;
    counters every ``metrics_period``."""

    def __init__(
        self,
        settings: Settings,
        repo: Repository,
        store: RowStore,
        inbox: Inbox,
        out: Outputs,
        rec: Recording | None = None,
        membership: Membership | None = None,
    ) -> None:
        self._period = settings.metrics_period
        self._repo, self._store, self._inbox, self._out, self._rec = repo, store, inbox, out, rec
        self._handlers = {"request": self.on_request, "read": self.on_read}
        self._handlers.update(alive=self.on_alive, ring=self.on_ring_query)
        self._p, self._epoch = wire.prefix(settings.fleet), settings.mission or 0.0
        self.membership = membership or Membership(settings.n, 1.0, enabled=False)
        repo.rings.set(self.membership.current)
        self.ring_history: list[dict[str, Any]] = []
        self._note_ring(time.time(), (), ())  # the ring served from the start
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
            ring_due = self.membership.due() - time.time()
            self._inbox.wait(max(0.0, min(self._next_tick - now, ring_due)))
            self.serve(self._inbox.drain(MAX_BATCH))
            if self.membership.due() <= time.time():
                self.tick_ring(time.time())

    def serve(self, batch: list[Item]) -> None:
        """Handle ``batch``, commit its rows in one transaction, then send its replies."""
        if not batch:
            return
        self._repo.begin_batch()
        for kind, item, arrived in batch:
            self._handlers[kind](item, arrived)
        self._repo.commit()  # before any reply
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

    def on_alive(self, sample: Any, arrived: float) -> None:
        """An agent's liveliness token (``alive/agent/<i>``) appeared or went."""
        try:
            i = wire.agent_of_key(str(sample.key_expr), wire.alive_key(self._p, "agent", "*"))
        except wire.WireError:
            return
        alive = sample.kind == zenoh.SampleKind.PUT
        self._ring_changed(self.membership.on_token(time.time(), i, alive))

    def on_ring_query(self, query: Any, arrived: float) -> None:
        """A get on the ring: the ``RingState`` served."""
        out = [(wire.ring_key(self._p), self._repo.rings.encoded)]
        self._outbox.append((partial(_answer_query, query, out), arrived))

    def tick_ring(self, wall: float) -> None:
        """The members whose absence reached the grace by ``wall`` [s, wall clock] leave."""
        self._ring_changed(self.membership.tick(wall))

    def _ring_changed(self, change: Change | None) -> None:
        """A new ring: stored, served in every reply from now on, published."""
        if change is None:
            return
        self._repo.set_ring(change.ring)
        self._out.ring(self._repo.rings.encoded)
        entry = self._note_ring(change.t, change.gone, change.back)
        print(
            f"cloud: ring version {entry['version']}: members {entry['members']} "
            f"(left {list(change.gone)}, let in {list(change.back)}) at t = {entry['t']:.2f} s",
            file=sys.stderr,
            flush=True,
        )

    def _note_ring(self, wall: float, gone: Iterable[int], back: Iterable[int]) -> dict[str, Any]:
        """The ring served into the history and the recording, with the mission time [s]
        (wall clock − ``mission``) it began."""
        ring = self._repo.rings.ring
        entry = {"version": ring.version, "members": list(ring.members), "t": wall - self._epoch}
        self.ring_history.append(entry)
        if self._rec is not None:
            record_ring(self._rec, entry["t"], ring.version, entry["members"], [*gone], [*back])
        return entry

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


def _answer_query(query: Any, out: Replies) -> bool:
    """Send ``out`` to ``query`` and finalise it; False when Zenoh refused."""
    with query:
        try:
            if isinstance(out, bytes):
                query.reply_err(out)
            else:
                for key, payload in out:
                    query.reply(key, payload)
        except zenoh.ZError:
            return False
    return True


def _archived_note(db: Path, store: RowStore) -> str:
    when, was = store.archived_mission, "an earlier mission (not recorded which)"
    if when is not None:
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

    restore_signals = on_stop_signals(inbox.request_stop)
    try:
        with RowStore(
            settings.db, durability=settings.durability, mission=settings.mission
        ) as store:
            if store.archived:
                print(_archived_note(settings.db, store), file=sys.stderr, flush=True)
            table = RowTable(settings.n, store.load_all())
            repo = Repository(p, table, store, row_check(settings))
            rec = Recording(settings.run_dir or Path("."), "cloud", settings.recording_id)
            service: dict[str, Any] = {}  # the requests' service times and rings, once served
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
                if settings.run_dir is not None:
                    (settings.run_dir / "metrics").mkdir(parents=True, exist_ok=True)
                    final = {**repo.counters(), **service, "rows_archived": store.archived}
                    write_json(settings.run_dir / "metrics" / "cloud.json", final, indent=1)
    finally:
        restore_signals()
        if settings.ready_file is not None:
            settings.ready_file.unlink(missing_ok=True)
        inbox.close()
    return 0


def _open_access(listen: tuple[str, ...], secrets: Path | None = None) -> zenoh.Session:
    """The direct link's session: a router of its own listening on ``listen`` for the access
    channel, secured with ``secrets`` (:mod:`deploy.base.security`); a clear exit on failure."""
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
) -> dict[str, Any]:
    """Run a :class:`Cloud` inside its Zenoh entities; the run's service times and ring."""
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
    ring = session.declare_publisher(wire.ring_key(p))
    out = Outputs(reply, metrics.put, ring.put)
    cloud = Cloud(settings, repo, store, inbox, out, rec, membership_of(settings, store))
    inputs = [
        channel.declare_subscriber(wire.request_key(p, "*"), direct(inbox.sink("request"))),
        session.declare_queryable(wire.row_key(p, "*"), direct(inbox.sink("read")), complete=True),
        session.declare_queryable(wire.ring_key(p), direct(inbox.sink("ring")), complete=True),
        session.liveliness().declare_subscriber(
            wire.alive_key(p, "agent", "*"), direct(inbox.sink("alive")), history=True
        ),
    ]
    token = session.liveliness().declare_token(wire.alive_key(p, ROLE, NAME))
    rows, access = repo.counters()["rows"], list(settings.access_listen)
    write_ready(settings.ready_file, {"prefix": p, "rows": rows, "access": access})
    cloud.run()
    _undeclare(inputs)
    cloud.serve(inbox.drain(MAX_BACKLOG))  # what arrived before the inputs were undeclared
    _undeclare([token, metrics, ring, *replies])
    return {**cloud.served.summary(), "ring_history": cloud.ring_history}


def membership_of(settings: Settings, store: RowStore) -> Membership:
    """The membership watch of ``settings`` from the ring in ``store`` (recorded there if it
    is a new one): off without ``membership_grace_s``, absences counted from t = 0."""
    grace = settings.membership_grace_s
    start = -math.inf if settings.mission is None else settings.mission
    stored = store.load_ring()
    m = Membership(settings.n, grace or 1.0, grace is not None, stored, time.time(), start)
    if stored != m.current:
        store.put_ring(m.current)
    return m


def _undeclare(entities: Iterable[Any]) -> None:
    for entity in entities:
        entity.undeclare()
