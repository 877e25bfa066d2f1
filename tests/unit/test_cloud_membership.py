"""Unit tests of the cloud's ring membership: the pure watch (cloud.membership), the ring kept
beside Table I in SQLite, and the Repository and Cloud shell serving it (in-memory fakes of
Zenoh's samples and queries)."""

from __future__ import annotations

import math
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh

from agent.core.membership import Ring, full_ring
from agent.core.row import CloudRow
from cloud.membership import Membership, RingBook
from cloud.service import Cloud, Outputs, Repository, Settings, membership_of
from cloud.store import RowStore
from cloud.table import RowTable
from deploy.base import wire
from deploy.base.inbox import Inbox
from tests.unit.test_repository import Query, Sample

P = wire.prefix("t")
GRACE = 3.0


def row(agent: int, tau: float, ring: int = 0) -> CloudRow:
    return CloudRow(agent, tau, (0.0, 1.0), 0.5, tau + 0.5, ring)


def watch(n: int = 5, **kw: Any) -> Membership:
    """A watch from t = 0 with every agent's token there."""
    m = Membership(n, GRACE, **kw)
    for i in range(1, n + 1):
        assert m.on_token(0.0, i, True) is None
    return m


# ------------------------------------------------------------------ the pure watch


def test_an_agent_leaves_once_its_token_is_gone_for_the_grace() -> None:
    m = watch()
    assert m.on_token(10.0, 3, False) is None
    assert m.due() == 10.0 + GRACE
    assert m.tick(10.0 + GRACE - 1e-6) is None
    change = m.tick(10.0 + GRACE)
    assert change is not None
    assert change.ring == Ring(1, (1, 2, 4, 5)) and change.gone == (3,) and change.back == ()
    assert change.ring.neighbour(2) == 4 and change.ring.beta_star == pytest.approx(math.pi / 2)
    assert m.tick(20.0) is None and m.due() == math.inf


def test_a_token_back_within_the_grace_changes_nothing() -> None:
    m = watch()
    m.on_token(10.0, 3, False)
    assert m.on_token(11.0, 3, True) is None
    assert m.tick(100.0) is None and m.current == full_ring(5)


def test_an_agent_back_is_let_in_at_once_as_the_next_version() -> None:
    m = watch()
    m.on_token(10.0, 3, False)
    m.tick(20.0)
    change = m.on_token(30.0, 3, True)
    assert change is not None and change.ring == Ring(2, (1, 2, 3, 4, 5)) and change.back == (3,)
    assert [c.ring.version for c in m.history] == [1, 2]


def test_changes_due_together_make_one_version() -> None:
    m = watch()
    m.on_token(10.0, 2, False)
    m.on_token(10.5, 4, False)
    change = m.tick(14.0)
    assert change is not None and change.ring == Ring(1, (1, 3, 5)) and change.gone == (2, 4)


def test_members_never_seen_are_gone_from_the_start_of_the_mission() -> None:
    """Before t = 0 (``start``) the agents are still starting: nobody's absence counts; an
    agent that never shows up leaves ``grace_s`` after it."""
    m = Membership(3, GRACE, now=0.0, start=8.0)
    m.on_token(1.0, 1, True)
    m.on_token(2.0, 2, True)
    assert m.due() == 8.0 + GRACE
    assert m.tick(10.9) is None
    change = m.tick(11.0)
    assert change is not None and change.ring == Ring(1, (1, 2))


def test_members_never_seen_wait_for_the_first_token_of_the_fleet() -> None:
    """A fleet that starts late (after t = 0) is not taken apart before its agents come up:
    the grace of a member never seen runs from the first token of any agent."""
    m = Membership(3, GRACE, now=0.0, start=8.0)
    assert m.due() == math.inf and m.tick(100.0) is None
    m.on_token(20.0, 1, True)
    m.on_token(21.0, 2, True)
    assert m.due() == 20.0 + GRACE and m.tick(22.9) is None
    change = m.tick(23.0)
    assert change is not None and change.ring == Ring(1, (1, 2))


def test_a_restored_ring_and_tokens_outside_the_fleet() -> None:
    m = Membership(5, GRACE, ring=Ring(4, (1, 2, 4, 5)), now=50.0)
    assert m.on_token(50.0, 9, True) is None  # not of this fleet: ignored
    for i in (1, 2, 4, 5):
        assert m.on_token(50.0, i, True) is None
    change = m.on_token(51.0, 3, True)
    assert change is not None and change.ring == Ring(5, (1, 2, 3, 4, 5))
    with pytest.raises(ValueError, match="does not fit a fleet of 3"):
        Membership(3, GRACE, ring=Ring(2, (1, 4)))
    with pytest.raises(ValueError, match="grace_s"):
        Membership(3, 0.0)


def test_disabled_the_ring_is_the_full_ring_forever() -> None:
    m = watch(enabled=False)
    m.on_token(1.0, 3, False)
    assert m.tick(1e6) is None and m.current == full_ring(5)
    back = Membership(5, GRACE, enabled=False, ring=Ring(3, (1, 2, 5)))
    assert back.current == Ring(4, (1, 2, 3, 4, 5))  # never a version back


def test_the_last_agent_gone_leaves_an_empty_ring_and_comes_back() -> None:
    m = watch(n=2)
    m.on_token(1.0, 1, False)
    m.on_token(1.0, 2, False)
    change = m.tick(5.0)
    assert change is not None and change.ring == Ring(1, ())
    again = m.on_token(6.0, 2, True)
    assert again is not None and again.ring == Ring(2, (2,)) and again.ring.neighbour(2) == 2


def test_the_ring_book_lets_agents_read_the_neighbours_of_every_ring_held() -> None:
    book = RingBook(5)
    assert [book.readable(2, a) for a in range(1, 6)] == [False, True, True, False, False]
    book.set(Ring(1, (1, 2, 4, 5)))
    assert book.readable(2, 4) and book.readable(2, 3)  # the old neighbour still
    assert not book.readable(1, 4)
    assert wire.decode(book.encoded) == wire.RingState(1, (1, 2, 4, 5)) == book.state


# ------------------------------------------------------------------ the store


def test_the_ring_is_kept_with_the_rows_of_its_mission(tmp_path: Path) -> None:
    db = tmp_path / "c.sqlite"
    with RowStore(db, mission=100.0) as store:
        assert store.load_ring() is None
        store.put_ring(full_ring(5))
        store.put_ring(Ring(1, (1, 2, 4, 5)))
        store.put(row(2, 3.0, ring=1))
    with RowStore(db, mission=100.0) as store:  # a restart of the cloud: the same ring
        assert store.load_ring() == Ring(1, (1, 2, 4, 5))
        assert [r.version for r in store.rings()] == [0, 1]
        assert store.load_all() == {2: row(2, 3.0, ring=1)}
    with RowStore(db, mission=200.0) as store:  # a new mission: no ring, its rows archived
        assert store.load_ring() is None and store.load_all() == {}
        assert store.archive() == [(100.0, row(2, 3.0, ring=1))]
        store.put_ring(Ring(0, (1, 2)))
        assert store.load_ring() == Ring(0, (1, 2))


def test_a_file_whose_rows_carry_no_ring_is_opened(tmp_path: Path) -> None:
    """A file written before rows carried their ring version gets the column (0)."""
    db = tmp_path / "old.sqlite"
    conn = sqlite3.connect(db)
    conn.execute(
        "CREATE TABLE rows (agent INTEGER PRIMARY KEY, tau REAL NOT NULL, phi_x REAL NOT NULL,"
        " phi_y REAL NOT NULL, omega REAL NOT NULL, tau_next REAL NOT NULL,"
        " written_at REAL NOT NULL)"
    )
    conn.execute("INSERT INTO rows VALUES (1, 2.0, 0.0, 1.0, 0.5, 2.5, 0.0)")
    conn.commit()
    conn.close()
    with RowStore(db) as store:
        assert store.load_all() == {1: row(1, 2.0)}
        store.put(row(1, 3.0, ring=2))
        assert store.load_all() == {1: row(1, 3.0, ring=2)}


def test_the_cloud_starts_from_the_stored_ring(tmp_path: Path) -> None:
    with RowStore(tmp_path / "c.sqlite", mission=1.0) as store:
        fresh = membership_of(Settings("t", 4, tmp_path / "c.sqlite", mission=1.0), store)
        assert fresh.enabled is False and store.load_ring() == full_ring(4)
        store.put_ring(Ring(1, (1, 3, 4)))
        on = Settings("t", 4, tmp_path / "c.sqlite", mission=1.0, membership_grace_s=2.0)
        m = membership_of(on, store)
        assert m.enabled and m.current == Ring(1, (1, 3, 4)) and m.grace_s == 2.0


# ------------------------------------------------------------------ the repository and shell


def ask(repo: Repository, asker: int, msg: Any) -> wire.CloudReply:
    out = repo.request(wire.request_key(P, asker), wire.encode(msg))
    assert out is not None and out[0] == asker
    reply = wire.decode(out[1], wire.CloudReply)
    assert isinstance(reply, wire.CloudReply)
    return reply


def test_every_reply_carries_the_ring_and_reads_follow_it(tmp_path: Path) -> None:
    with RowStore(tmp_path / "c.sqlite") as store:
        repo = Repository(P, RowTable(5), store)
        full = wire.RingState(0, (1, 2, 3, 4, 5))
        assert ask(repo, 2, wire.RowRequest(1, 3)).ring == full
        refused = ask(repo, 2, wire.RowRequest(2, 4))
        assert isinstance(refused.body, wire.ErrorReply) and refused.body.reason == "forbidden"
        assert refused.ring == full
        repo.set_ring(Ring(1, (1, 2, 4, 5)))
        assert store.load_ring() == Ring(1, (1, 2, 4, 5))  # committed before it is served
        now = wire.RingState(1, (1, 2, 4, 5))
        reply = ask(repo, 2, wire.RowRequest(3, 4))
        assert reply.body == wire.NoRow(4) and reply.ring == now
        ack = ask(repo, 2, wire.RowUpload(4, row(2, 1.0, ring=1)))
        assert ack.body == wire.WriteAck(2, 1.0, True, "stored") and ack.ring == now
        assert store.load_all() == {2: row(2, 1.0, ring=1)}
        assert ask(repo, 2, wire.RowRequest(5, 3)).body == wire.NoRow(3)  # the old neighbour
        values = repo.counters()
        assert values["ring_version"] == 1 and values["ring_live"] == 4
        assert values["ring_changes"] == 1


@dataclass
class Token:
    """A liveliness sample of Zenoh: its key and whether the token appeared or went."""

    key_expr: str
    kind: Any


def token(i: int, alive: bool) -> Token:
    kind = zenoh.SampleKind.PUT if alive else zenoh.SampleKind.DELETE
    return Token(wire.alive_key(P, "agent", str(i)), kind)


def test_the_shell_changes_the_ring_on_tokens_and_publishes_it(tmp_path: Path) -> None:
    """Tokens in, the ring out: pushed on a change, served to a get, carried by the next
    reply; a token of another key is ignored."""
    inbox = Inbox()
    with RowStore(tmp_path / "c.sqlite") as store:
        repo = Repository(P, RowTable(3), store)
        pushed: list[Any] = []
        replies: list[wire.CloudReply] = []

        def reply(asker: int, payload: bytes) -> bool:
            replies.append(wire.decode(payload, wire.CloudReply))
            return True

        out = Outputs(reply, lambda b: None, lambda b: pushed.append(wire.decode(b)))
        m = Membership(3, 0.05, now=time.time())
        cloud = Cloud(Settings("t", 3, tmp_path / "c.sqlite"), repo, store, inbox, out, None, m)
        cloud.serve([("alive", token(i, True), 0.0) for i in (1, 2, 3)])
        cloud.serve([("alive", Token(f"{P}/alive/agent/x", zenoh.SampleKind.PUT), 0.0)])
        assert pushed == [] and m.current == full_ring(3)
        cloud.serve([("alive", token(2, False), 0.0)])
        assert m.current == full_ring(3) and m.due() < math.inf
        cloud.tick_ring(m.due())  # (the loop ticks it when due)
        assert m.current == Ring(1, (1, 3))
        assert pushed == [wire.RingState(1, (1, 3))]
        query = Query(wire.ring_key(P))
        request = Sample(wire.request_key(P, 1), wire.encode(wire.RowRequest(9, 3)))
        cloud.serve([("ring", query, 0.0), ("request", request, 0.0)])
        assert [wire.decode(d) for _, d in query.replies] == [wire.RingState(1, (1, 3))]
        assert replies[-1].ring == wire.RingState(1, (1, 3)) and replies[-1].body == wire.NoRow(3)
        cloud.serve([("alive", token(2, True), 0.0)])
        assert pushed[-1] == wire.RingState(2, (1, 2, 3))
        assert [h["version"] for h in cloud.ring_history] == [0, 1, 2]
        assert store.load_ring() == Ring(2, (1, 2, 3))
    inbox.close()
