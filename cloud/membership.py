"""The ring's membership as the cloud decides it (pure: no I/O, no clock; not the paper, whose
ring is fixed; docs/MEMBERSHIP.md, "Runtime").  A member whose liveliness token is gone for
``grace_s`` [s] leaves the ring; an agent off it whose token is back is let in; the changes due at
one instant make one version.  A member never seen counts as gone only from the first token of
any agent, and not before the watch began nor before ``start`` (the mission's t = 0).  Times are
s on any one clock of the caller's (the cloud's wall clock).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from agent.core.membership import Ring, full_ring
from deploy.base import wire


@dataclass(frozen=True, slots=True)
class Change:
    """A new ring at ``t``: who left (``gone``) and who came in (``back``)."""

    t: float
    ring: Ring
    gone: tuple[int, ...]
    back: tuple[int, ...]


@dataclass(slots=True)
class Membership:
    """The ring of a fleet of ``n`` agents, starting from ``ring`` (the persisted one, or the
    full ring), watched from ``now``; ``start``: before it nobody's absence counts."""

    n: int
    grace_s: float
    enabled: bool = True
    ring: Ring | None = None
    now: float = 0.0
    start: float = -math.inf
    _present: set[int] = field(default_factory=set)
    _gone_since: dict[int, float] = field(default_factory=dict)  # seen, then gone
    _unseen: set[int] = field(default_factory=set)  # never seen since the watch began
    _first_token: float = math.inf  # when the first token of any agent was seen
    history: list[Change] = field(default_factory=list)

    def __post_init__(self) -> None:
        if type(self.n) is not int or self.n < 1:
            raise ValueError(f"fleet.n = {self.n!r}: expected an integer >= 1")
        if not self.grace_s > 0:
            raise ValueError(f"membership.grace_s = {self.grace_s!r}: expected > 0")
        full, ring = full_ring(self.n), self.ring
        if ring is None:
            ring = full
        elif not self.enabled and ring.members != full.members:  # back to the fixed ring
            ring = Ring(ring.version + 1, full.members)
        if any(a > self.n for a in ring.members):
            raise ValueError(f"ring {ring.members} does not fit a fleet of {self.n} agents")
        self.ring = ring
        self._unseen = set(range(1, self.n + 1))

    @property
    def current(self) -> Ring:
        """The ring as it stands."""
        assert self.ring is not None
        return self.ring

    def on_token(self, t: float, i: int, alive: bool) -> Change | None:
        """Agent i's token appeared (``alive``) or went at ``t``; the change it makes at once
        (someone let in), if any.  Tokens of agents outside 1..n are ignored."""
        if not 1 <= i <= self.n:
            return None
        if alive:
            self._present.add(i)
            self._gone_since.pop(i, None)
            self._unseen.discard(i)
            self._first_token = min(self._first_token, t)
        elif i in self._present:
            self._present.discard(i)
            self._gone_since[i] = t
        return self.tick(t)

    def _absent_since(self) -> dict[int, float]:
        """Since when each absent member counts as gone."""
        out = {a: s for a, s in self._gone_since.items() if a in self.current}
        unseen = max(self._first_token, self.now, self.start)
        out.update({a: unseen for a in self._unseen if a in self.current})
        return out

    def due(self) -> float:
        """When the next member's absence reaches the grace (inf: none is due)."""
        return min(self._absent_since().values(), default=math.inf) + self.grace_s

    def tick(self, t: float) -> Change | None:
        """The change due at ``t``: members gone for ``grace_s`` leave, present agents off
        the ring come in, as one new version (None: nothing changes)."""
        ring = self.current
        if not self.enabled:
            return None
        absent = self._absent_since()
        gone = tuple(a for a in ring.members if a in absent and t >= absent[a] + self.grace_s)
        back = tuple(sorted(a for a in self._present if a not in ring))
        if not gone and not back:
            return None
        members = tuple(sorted({*ring.members, *back} - set(gone)))
        self.ring = Ring(ring.version + 1, members)
        change = Change(t, self.ring, gone, back)
        self.history.append(change)
        return change


class RingBook:
    """The ring the cloud serves beside Table I: the current :class:`Ring`, its ``RingState``
    encoded once for every reply, and which rows each agent may read: its own, and its
    neighbour's on the fixed ring and on every ring held since the book was opened (an agent
    that has not learnt the latest ring yet asks for the neighbour of the one it holds)."""

    def __init__(self, n: int) -> None:
        self._readable: dict[int, set[int]] = {i: {i, i % n + 1} for i in range(1, n + 1)}
        self.set(full_ring(n))

    def set(self, ring: Ring) -> None:
        """Serve ``ring`` from now on."""
        self.ring: Ring = ring
        self.state = wire.ring_state(ring)
        self.encoded = wire.encode(self.state)
        for i in ring.members:
            self._readable[i].add(ring.neighbour(i))

    def readable(self, asker: int, agent: int) -> bool:
        """Whether agent ``asker`` (1..n) may read the row of ``agent``."""
        return agent in self._readable[asker]
