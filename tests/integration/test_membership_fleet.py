"""Real processes on loopback: the cloud's ring membership behind a Zenoh router.

A client session plays the agents: it declares their liveliness tokens and their access
channels.  The cloud (``--membership-grace-s``) takes an agent whose token went off the ring
after the grace, publishes each new ring on ``ring``, answers gets on it, carries it in every
reply, keeps it in SQLite through a SIGKILL, and lets the agent in again when its token is back.
The whole fleet flying through an agent's death is the fault scenario ``agent_leave``
(deploy/faults/membership.py).
"""

from __future__ import annotations

import queue
import time
from typing import Any

import pytest
import zenoh

from deploy.base import wire
from tests.integration.test_cloud_service import (  # noqa: F401 (fixtures)
    TIMEOUT,
    Children,
    Fleet,
    N,
    children,
    fleet,
    session,
    start_cloud,
)

pytestmark = pytest.mark.integration

GRACE_S = 0.5
WAIT_S = 10.0  # a ring change is expected within this [s] (the grace, plus a loaded machine)


class Rings:
    """The rings the cloud publishes, as they arrive."""

    def __init__(self, s: zenoh.Session, p: str) -> None:
        self.got: queue.SimpleQueue[wire.RingState] = queue.SimpleQueue()
        self.sub = s.declare_subscriber(
            wire.ring_key(p), lambda smp: self.got.put(wire.decode(smp.payload.to_bytes()))
        )

    def next(self, deadline_s: float = WAIT_S) -> wire.RingState:
        try:
            return self.got.get(timeout=deadline_s)
        except queue.Empty:
            pytest.fail(f"no ring published within {deadline_s} s")


def queried(s: zenoh.Session, p: str) -> wire.RingState:
    """The cloud's answer to a get on the ring (asked again while its queryable is not yet
    known to the router)."""
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        replies = [r for r in s.get(wire.ring_key(p), timeout=TIMEOUT) if r.ok is not None]
        if replies:
            assert len(replies) == 1
            msg = wire.decode(replies[0].ok.payload.to_bytes(), wire.RingState)
            assert isinstance(msg, wire.RingState)
            return msg
        time.sleep(0.05)
    pytest.fail(f"no answer to a get on the ring within {WAIT_S} s")


def access(s: zenoh.Session, p: str, i: int, msg: Any) -> wire.CloudReply:
    """One request on agent i's access channel, its reply (retried while the link comes up)."""
    got: queue.SimpleQueue[wire.CloudReply] = queue.SimpleQueue()
    sub = s.declare_subscriber(
        wire.reply_key(p, i), lambda smp: got.put(wire.decode(smp.payload.to_bytes()))
    )
    try:
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            s.put(wire.request_key(p, i), wire.encode(msg))
            try:
                return got.get(timeout=TIMEOUT)
            except queue.Empty:
                continue
        pytest.fail(f"agent {i}'s channel got no answer in {WAIT_S} s")
    finally:
        sub.undeclare()


def test_the_ring_follows_the_tokens_and_survives_a_kill_of_the_cloud(
    children: Children,  # noqa: F811
    fleet: Fleet,  # noqa: F811
    session: zenoh.Session,  # noqa: F811
) -> None:
    p = fleet.p
    rings = Rings(session, p)
    tokens = {
        i: session.liveliness().declare_token(wire.alive_key(p, "agent", str(i)))
        for i in range(1, N + 1)
    }
    grace = ("--membership-grace-s", str(GRACE_S), "--epoch", repr(time.time()))
    cloud = start_cloud(children, fleet, "cloud", *grace)
    full = wire.RingState(0, tuple(range(1, N + 1)))
    assert queried(session, p) == full
    reply = access(session, p, 1, wire.RowRequest(1, 2))
    assert reply.body == wire.NoRow(2) and reply.ring == full

    tokens.pop(3).undeclare()  # agent 3's process is gone
    left = rings.next()
    assert left == wire.RingState(1, (1, 2, 4)) and queried(session, p) == left
    reply = access(session, p, 2, wire.RowRequest(2, 4))  # agent 2 now follows agent 4
    assert reply.body == wire.NoRow(4) and reply.ring == left

    children.kill(cloud)  # SIGKILL: the ring is in SQLite beside the rows
    start_cloud(children, fleet, "cloud-2", *grace)
    assert queried(session, p) == left

    tokens[3] = session.liveliness().declare_token(wire.alive_key(p, "agent", "3"))
    assert rings.next() == wire.RingState(2, (1, 2, 3, 4))
    for token in tokens.values():
        token.undeclare()
    rings.sub.undeclare()
