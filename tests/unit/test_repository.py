"""Unit tests of cloud.service.Repository's hand-over of committed rows to the recording."""

from __future__ import annotations

from pathlib import Path

from agent.core.row import CloudRow
from cloud.service import Repository
from cloud.store import RowStore
from cloud.table import RowTable
from deploy.base import wire


def test_each_committed_row_is_handed_over_once(tmp_path: Path) -> None:
    """A read, a duplicate or a rejected upload after a commit hands over nothing again; a
    batch hands over its rows in commit order."""
    p = wire.prefix("t")
    with RowStore(tmp_path / "c.sqlite") as store:
        repo = Repository(p, RowTable(3), store)
        repo.keep_committed = True
        r1, r2 = CloudRow(1, 1.0, (1.0, 0.0), 0.5, 1.5), CloudRow(2, 1.0, (0.0, 1.0), 0.5, 1.5)
        channel = wire.request_key(p, 1)
        repo.request(channel, wire.encode(wire.RowUpload(1, r1)))
        repo.request(channel, wire.encode(wire.RowRequest(2, 2)))  # a read
        repo.request(channel, wire.encode(wire.RowUpload(3, r1)))  # a duplicate
        assert repo.take_committed() == [r1]
        assert repo.take_committed() == []
        repo.begin_batch()
        repo.request(wire.request_key(p, 2), wire.encode(wire.RowUpload(4, r2)))
        assert repo.take_committed() == []  # not committed yet
        repo.commit()
        assert repo.take_committed() == [r2]
        quiet = Repository(p, RowTable(3), store)  # keep_committed off: nothing is kept
        quiet.request(channel, wire.encode(wire.RowUpload(5, CloudRow(1, 2.0, (1.0, 0.0), 0.5, 2.5))))
        assert quiet.take_committed() == []


def test_a_datagram_is_served_by_the_channels_rules(tmp_path: Path) -> None:
    """The fast path's ``FastRequest``: the same answers as on ``cloud/req/<asker>``, the row
    on disk before its ack, refusals for rows the asker may not read and askers outside the
    fleet, junk counted without a reply."""
    p = wire.prefix("t")
    db = tmp_path / "c.sqlite"
    row = CloudRow(2, 1.0, (0.0, 1.0), 0.5, 1.5)
    with RowStore(db) as store:
        repo = Repository(p, RowTable(3), store)

        def ask(asker: int, msg: wire.RowRequest | wire.RowUpload) -> wire.CloudReply:
            out = repo.datagram(wire.encode(wire.FastRequest(asker, msg)))
            assert out is not None
            reply = wire.decode(out, wire.CloudReply)
            assert reply.req == msg.req
            # byte for byte what the Zenoh channel answers the same agent
            same = repo.request(wire.request_key(p, asker), wire.encode(msg))
            if not isinstance(msg, wire.RowUpload):
                assert same == (asker, out)
            return reply

        assert ask(2, wire.RowRequest(1, 3)).body == wire.NoRow(3)
        ack = ask(2, wire.RowUpload(2, row)).body
        assert ack == wire.WriteAck(2, 1.0, True, "stored")
        assert store.load_all() == {2: row}  # in SQLite, not only in the table, by the ack
        assert ask(1, wire.RowRequest(3, 2)).body == row  # agent 1 reads its neighbour 2
        forbidden = ask(1, wire.RowRequest(4, 3)).body
        assert isinstance(forbidden, wire.ErrorReply) and forbidden.reason == "forbidden"
        outside = ask(7, wire.RowRequest(5, 1)).body
        assert isinstance(outside, wire.ErrorReply) and outside.reason == "bad_agent"
        assert repo.datagram(b"\x00junk") is None
        assert repo.datagram(wire.encode(wire.RowRequest(6, 1))) is None  # no envelope
        counts = repo.counters()
        assert counts["datagrams"] == 5
        assert counts["rejected.undecodable"] == 1 and counts["rejected.wrong_kind"] == 1
