"""Table I of the paper: the cloud repository, one row per agent (pure: no I/O, no clock).

At each access ``tau_{i,k}`` agent i uploads ``(tau_{i,k}, phi_hat_i, omega_i, tau_{i,k+1})``,
overwriting row i (Section III).  A row can arrive late, twice or out of order, so
:func:`judge` applies, in order: ``agent`` not in 1..n -> ``bad_agent``; a non-finite value
-> ``non_finite``; no stored row or a newer ``tau`` -> stored; identical to the stored row ->
a duplicate (accepted, unchanged); same ``tau``, other content -> ``conflict``; older ``tau``
-> ``stale``.  The shape of ``phi_hat`` is checked by the wire schema.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final, TypeAlias

from agent.core.row import CloudRow

REJECT_REASONS: Final = ("bad_agent", "non_finite", "conflict", "stale")


@dataclass(frozen=True, slots=True)
class Accept:
    """The row is the stored row of its agent; ``changed`` is False for an exact duplicate."""

    changed: bool


@dataclass(frozen=True, slots=True)
class Reject:
    """The row was not stored; ``reason`` is one of :data:`REJECT_REASONS`."""

    reason: str


Verdict: TypeAlias = Accept | Reject


def judge(n: int, stored: CloudRow | None, row: CloudRow) -> Verdict:
    """Verdict on ``row`` for a fleet of ``n`` agents whose row ``row.agent`` is ``stored``."""
    if type(row.agent) is not int or not 1 <= row.agent <= n:
        return Reject("bad_agent")
    if not all(map(math.isfinite, (row.tau, *row.phi_hat, row.omega, row.tau_next))):
        return Reject("non_finite")
    if stored is None or row.tau > stored.tau:
        return Accept(changed=True)
    if row == stored:
        return Accept(changed=False)
    if row.tau == stored.tau:
        return Reject("conflict")
    return Reject("stale")


class RowTable:
    """The rows 1..n of a fleet of ``n`` agents, starting from ``rows`` (keyed by agent), with
    counters of the verdicts.  Raises ValueError for ``n`` < 1 or a starting row that does not
    fit (another fleet's data)."""

    def __init__(self, n: int, rows: Mapping[int, CloudRow] | None = None) -> None:
        if type(n) is not int or n < 1:
            raise ValueError(f"fleet size n={n!r} must be an int >= 1")
        self.n = n  # number of agents N
        self._rows: dict[int, CloudRow] = {}
        self._counts: Counter[str] = Counter()
        for agent, row in (rows or {}).items():
            verdict = judge(n, None, row)
            if agent != row.agent or isinstance(verdict, Reject):
                raise ValueError(f"starting row {agent}: {row!r} does not fit a fleet of {n}")
            self._rows[agent] = row

    def get(self, agent: int) -> CloudRow | None:
        """The stored row of ``agent``, or None if it has not written one yet."""
        return self._rows.get(agent)

    def rows(self) -> dict[int, CloudRow]:
        """A copy of every stored row, keyed by agent."""
        return dict(self._rows)

    def apply(self, row: CloudRow) -> Verdict:
        """Store ``row`` if the rules above accept it, and count the verdict."""
        verdict = judge(self.n, self._rows.get(row.agent), row)
        if isinstance(verdict, Reject):
            self._counts[f"rejected.{verdict.reason}"] += 1
        elif verdict.changed:
            self._rows[row.agent] = row
            self._counts["accepted"] += 1
        else:
            self._counts["duplicates"] += 1
        return verdict

    def counters(self) -> dict[str, int]:
        """``accepted``, ``duplicates`` and ``rejected.<reason>`` for every reason (0 if none)."""
        out = {"accepted": 0, "duplicates": 0}
        out.update({f"rejected.{r}": 0 for r in REJECT_REASONS})
        out.update(self._counts)
        return out
