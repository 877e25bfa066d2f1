"""Unit tests of cloud.service: the Repository's access-channel rules and the Cloud shell's
batches (replies only after the group commit), with in-memory fakes of Zenoh's samples and
queries."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agent.core.row import CloudRow
from cloud.service import Cloud, Outputs, Repository, Settings
from cloud.store import RowStore
from cloud.table import RowTable
from deploy.base import wire
from deploy.base.inbox import Inbox

P = wire.prefix("t")


def row(agent: int, tau: float) -> CloudRow:
    return CloudRow(agent, tau, (0.0, 1.0), 0.5, tau + 0.5)


def test_each_committed_row_is_handed_over_once(tmp_path: Path) -> None:
    """A read, a duplicate or a rejected upload after a commit hands over nothing again; a
    batch hands over its rows in commit order."""
    with RowStore(tmp_path / "c.sqlite") as store:
        repo = Repository(P, RowTable(3), store)
        repo.keep_committed = True
        r1, r2 = CloudRow(1, 1.0, (1.0, 0.0), 0.5, 1.5), CloudRow(2, 1.0, (0.0, 1.0), 0.5, 1.5)
        channel = wire.request_key(P, 1)
        repo.request(channel, wire.encode(wire.RowUpload(1, r1)))
        repo.request(channel, wire.encode(wire.RowRequest(2, 2)))  # a read
        repo.request(channel, wire.encode(wire.RowUpload(3, r1)))  # a duplicate
        assert repo.take_committed() == [r1]
        assert repo.take_committed() == []
        repo.begin_batch()
        repo.request(wire.request_key(P, 2), wire.encode(wire.RowUpload(4, r2)))
        assert repo.take_committed() == []  # not committed yet
        repo.commit()
        assert repo.take_committed() == [r2]
        quiet = Repository(P, RowTable(3), store)  # keep_committed off: nothing is kept
        quiet.request(
            channel, wire.encode(wire.RowUpload(5, CloudRow(1, 2.0, (1.0, 0.0), 0.5, 2.5)))
        )
        assert quiet.take_committed() == []


def test_the_access_channel_rules(tmp_path: Path) -> None:
    """Agent i reads rows i and i mod N + 1 only, writes row i only, gets an acknowledgement
    only once the row is in SQLite; askers outside the fleet are refused; junk is counted
    and not answered."""
    with RowStore(tmp_path / "c.sqlite") as store:
        repo = Repository(P, RowTable(3), store)

        def ask(asker: int, msg: wire.RowRequest | wire.RowUpload) -> Any:
            out = repo.request(wire.request_key(P, asker), wire.encode(msg))
            assert out is not None and out[0] == asker
            reply = wire.decode(out[1], wire.CloudReply)
            assert reply.req == msg.req
            return reply.body

        assert ask(2, wire.RowRequest(1, 3)) == wire.NoRow(3)
        assert ask(2, wire.RowUpload(2, row(2, 1.0))) == wire.WriteAck(2, 1.0, True, "stored")
        assert store.load_all() == {2: row(2, 1.0)}  # in SQLite, not only in the table
        assert ask(1, wire.RowRequest(3, 2)) == row(2, 1.0)  # agent 1 reads its neighbour 2
        assert ask(2, wire.RowRequest(4, 2)) == row(2, 1.0)  # and agent 2 its own row
        forbidden = ask(1, wire.RowRequest(5, 3))
        assert isinstance(forbidden, wire.ErrorReply) and forbidden.reason == "forbidden"
        assert ask(1, wire.RowUpload(6, row(2, 5.0))) == wire.WriteAck(
            2, 5.0, False, "key_mismatch"
        )
        assert ask(2, wire.RowUpload(7, row(2, 0.5))) == wire.WriteAck(2, 0.5, False, "stale")
        outside = ask(7, wire.RowRequest(8, 1))
        assert isinstance(outside, wire.ErrorReply) and outside.reason == "bad_agent"
        assert repo.request(wire.request_key(P, 1), b"\x00junk") is None
        assert repo.request(wire.request_key(P, 1), wire.encode(wire.NoRow(1))) is None
        assert repo.request(f"{P}/cloud/req/x", wire.encode(wire.RowRequest(9, 2))) is None
        counts = repo.counters()
        assert (counts["rejected.undecodable"], counts["rejected.wrong_kind"]) == (1, 1)
        assert (counts["rejected.bad_key"], counts["rejected.forbidden"]) == (1, 1)
        assert (counts["acks"], counts["accepted"], counts["rows"]) == (3, 1, 1)
        assert store.load_all() == {2: row(2, 1.0)}


# --------------------------------------------------------------------------- the shell


@dataclass
class Sample:
    key_expr: str
    data: bytes

    @property
    def payload(self) -> Any:
        data = self.data

        class Payload:
            def to_bytes(self) -> bytes:
                return data

        return Payload()


class KeyExpr:
    def __init__(self, key: str) -> None:
        self.key = key

    def intersects(self, other: str) -> bool:
        return self.key == other or (self.key.endswith("/*") and other.startswith(self.key[:-1]))


@dataclass
class Query:
    key: str
    parameters: dict[str, str] = field(default_factory=dict)
    replies: list[tuple[str, bytes]] = field(default_factory=list)
    errors: list[bytes] = field(default_factory=list)
    finalised: bool = False

    @property
    def key_expr(self) -> KeyExpr:
        return KeyExpr(self.key)

    def reply(self, key: str, payload: bytes) -> None:
        self.replies.append((key, payload))

    def reply_err(self, payload: bytes) -> None:
        self.errors.append(payload)

    def __enter__(self) -> Query:
        return self

    def __exit__(self, *exc: object) -> None:
        self.finalised = True


def test_a_batch_is_committed_before_any_of_its_replies(tmp_path: Path) -> None:
    """Uploads, reads and junk of one batch: each upload's row is in SQLite when its reply
    leaves, the replies leave in arrival order, junk gets none, and the row query reads rows
    accepted earlier in the same batch."""
    inbox = Inbox()
    with RowStore(tmp_path / "c.sqlite") as store:
        repo = Repository(P, RowTable(3), store)
        sent: list[tuple[int, Any, dict[int, CloudRow]]] = []

        def reply(asker: int, payload: bytes) -> bool:
            sent.append((asker, wire.decode(payload, wire.CloudReply), store.load_all()))
            return True

        metrics: list[bytes] = []
        cloud = Cloud(
            Settings("t", 3, tmp_path / "c.sqlite"),
            repo,
            store,
            inbox,
            Outputs(reply, metrics.append),
        )
        query = Query(wire.row_key(P, "*"), {wire.READER_PARAM: "3"})
        for asker, payload in [
            (1, wire.encode(wire.RowUpload(1, row(1, 1.0)))),
            (2, b"\x93junk"),
            (2, wire.encode(wire.RowUpload(2, row(2, 1.0)))),
            (3, wire.encode(wire.RowRequest(3, 1))),
        ]:
            inbox.put("request", Sample(wire.request_key(P, asker), payload))
        inbox.put("read", query)
        cloud.serve(inbox.drain())
        committed = {1: row(1, 1.0), 2: row(2, 1.0)}
        assert [(a, r.req, r.body) for a, r, _ in sent] == [
            (1, 1, wire.WriteAck(1, 1.0, True, "stored")),
            (2, 2, wire.WriteAck(2, 1.0, True, "stored")),
            (3, 3, row(1, 1.0)),
        ]
        assert all(on_disk == committed for _, _, on_disk in sent)
        assert query.finalised and not query.errors
        assert [wire.decode(data) for _, data in query.replies] == [
            *committed.values(),
            wire.NoRow(3),
        ]
        bad = Query(wire.row_key(P, 7))  # no agent of the fleet: an error reply
        cloud.serve([("read", bad, 0.0)])
        assert wire.decode(bad.errors[0], wire.ErrorReply).reason == "bad_agent"
        cloud.on_tick(0.0)
        values = wire.decode(metrics[-1], wire.Metrics).values
        assert values["served"] == 5 and values["rejected.undecodable"] == 1
        assert values["failed_replies"] == 0 and values["acks"] == 2
    inbox.close()


def test_the_loop_serves_as_inputs_arrive_and_stops_on_request(tmp_path: Path) -> None:
    """:meth:`Cloud.run` in its own thread: an input enqueued from another thread (as Zenoh's
    callbacks do) is served without waiting for the metrics tick, a reply Zenoh refuses is
    counted, and a stop requested from another thread (as the signal handler does) ends the
    loop."""
    import threading
    import time

    inbox = Inbox()
    with RowStore(tmp_path / "c.sqlite") as store:
        repo = Repository(P, RowTable(2), store)
        refused = threading.Event()

        def reply(asker: int, payload: bytes) -> bool:
            refused.set()
            return False

        metrics: list[bytes] = []
        settings = Settings("t", 2, tmp_path / "c.sqlite", metrics_period=60.0)
        cloud = Cloud(settings, repo, store, inbox, Outputs(reply, metrics.append))
        loop = threading.Thread(target=cloud.run)
        loop.start()
        t0 = time.monotonic()
        inbox.put("request", Sample(wire.request_key(P, 1), wire.encode(wire.RowRequest(1, 2))))
        assert refused.wait(10.0)
        assert time.monotonic() - t0 < 10.0  # well before the 60 s tick
        inbox.request_stop()
        loop.join(10.0)
        assert not loop.is_alive()
        assert cloud.failed_replies == 1 and cloud.served.count == 1
        assert len(metrics) == 1  # the first tick only, at start
    inbox.close()
