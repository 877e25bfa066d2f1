"""The interface every cloud-access rule implements: what it sees (the agent's own state at
the access and the neighbour's row) and what it answers.  One object per agent, so a rule may
remember the agent's past accesses (Rule C does).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from agent.core.row import CloudRow


@dataclass(frozen=True, slots=True)
class AccessContext:
    """What agent ``i`` knows when it schedules its next access.

    Attributes:
        i: the agent (1-based); ``j`` its neighbour on the live ring (``Ring.neighbour(i)``;
            i % N + 1 on the paper's full ring).
        tau: τ_{i,k}, the time of this access [s].
        omega: ω_{i,k} just computed by (8a), of β̂ (Rules A, B) or of (C0)'s b_i (Rule C) [rad/s].
        beta_hat: β̂_{i,k} from (12) [rad].
        row: the neighbour's row used for β̂ (its τ_{j,h}, φ̂_j, ω_{j,h}, τ_{j,h+1}).
        beta_noise: the std of β̂'s white noise [rad] the agent infers from its own poses
            (``agent.core.noise``); 0 on ideal poses (the simulator).
    """

    i: int
    j: int
    tau: float
    omega: float
    beta_hat: float
    row: CloudRow
    beta_noise: float = 0.0


class AccessRule(Protocol):
    """τ_{i,k+1} as an absolute time ≥ ``ctx.tau`` (the caller applies the minimum dwell), and
    the gap value the agent holds until then (β̂ itself under the paper's (8a))."""

    name: str

    def held_gap(self, beta_hat: float, omega_j: float) -> float: ...

    def next_access(self, ctx: AccessContext) -> float: ...


class HoldsBetaHat:
    """The paper's (8a): the agent holds β̂_{i,k} until its next access."""

    @staticmethod
    def held_gap(beta_hat: float, omega_j: float) -> float:
        return beta_hat
