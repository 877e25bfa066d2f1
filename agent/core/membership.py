"""The ring's membership: which agents are on the ring, under which version.

Outside the paper, which takes a fixed ring of N agents.  The cloud keeps one :class:`Ring`
beside Table I: the live agents in index order and a version that grows by one at every
change.  Each row carries the version it was written under (``CloudRow.ring``), so an agent
never pairs a row of one ring with the constants of another.  On the ring ``members``, agent
i follows the next member after it (wrapping), the target spacing is 2π/N_live and the graph
constants of Rule A (λ, δ, γ, eq. (27)) are those of the ring of N_live agents, agent i taking
the place of its position in ``members``.
"""

from __future__ import annotations

from dataclasses import dataclass

from agent.core.geometry import TWO_PI


@dataclass(frozen=True, slots=True)
class Ring:
    """The live ring: ``members`` (1-based agent ids, increasing) under ``version``."""

    version: int
    members: tuple[int, ...]

    def __post_init__(self) -> None:
        if not isinstance(self.version, int) or self.version < 0:
            raise ValueError(f"ring.version = {self.version!r}: expected an integer >= 0")
        m = self.members
        if any(not isinstance(a, int) or a < 1 for a in m):
            raise ValueError(f"ring.members = {m!r}: expected agent ids >= 1")
        if list(m) != sorted(set(m)):
            raise ValueError(f"ring.members = {m!r}: expected distinct ids in increasing order")

    @property
    def n(self) -> int:
        """N_live: the number of agents on the ring."""
        return len(self.members)

    def __contains__(self, i: object) -> bool:
        return i in self.members

    def position(self, i: int) -> int:
        """Agent i's place on the ring, 1-based (the index the paper's graph gives it)."""
        try:
            return self.members.index(i) + 1
        except ValueError:
            raise ValueError(f"agent {i} is not on the ring {self.members}") from None

    def neighbour(self, i: int) -> int:
        """The agent whose row agent i downloads: the next member after i, wrapping."""
        m = self.members
        return m[self.position(i) % len(m)]

    @property
    def beta_star(self) -> float:
        """2π/N_live: the angle of the regular polygon of the live ring."""
        return TWO_PI / len(self.members)

    def without(self, i: int) -> Ring:
        """This ring with agent i gone (the next version); itself if i is not on it."""
        if i not in self.members:
            return self
        return Ring(self.version + 1, tuple(a for a in self.members if a != i))

    def with_member(self, i: int) -> Ring:
        """This ring with agent i let in (the next version); itself if i is on it already."""
        if i in self.members:
            return self
        return Ring(self.version + 1, tuple(sorted((*self.members, i))))


def full_ring(n: int) -> Ring:
    """Version 0: all ``n`` agents of the fleet, the paper's ring."""
    return Ring(0, tuple(range(1, n + 1)))
