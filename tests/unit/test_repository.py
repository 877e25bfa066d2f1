"""Unit tests of cloud.service.Repository's hand-over of committed rows to the recording."""

from __future__ import annotations

from pathlib import Path

from agent.core.row import CloudRow
from cloud.service import Repository
from cloud.store import RowStore
from cloud.table import RowTable
from deploy import wire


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
