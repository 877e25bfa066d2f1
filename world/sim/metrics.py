"""Run records and the paper's metrics (Section VII-A).

t_c is "the first time instant such that an agent accesses the cloud and
|β_i(t) - 2π/N| ≤ 0.01 (2π/N)" for every i.  With agents not numbered counterclockwise the
angles sum to 2πm and the balanced formation has β_i = 2πm/N: the target angle is 2πm/N
(for m > 1 with gcd(m, N) > 1 agents would coincide; such runs are flagged ``degenerate``).
m is the winding the ring ends in: an agent that passes its neighbour on the way changes it,
and the record keeps the initial one beside it.

``waves`` counts the waves of accesses that run around the ring after t_c (Rule A's accesses
travel down the ring, agent k + 1 -> k, the way eq. (12) couples them): the most frequent
number of places where an agent's latest access is older than its successor's.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

CONVERGENCE_TOL = 0.01


@dataclass(frozen=True, slots=True)
class RunRecord:
    """The metrics of one run; ``freq_*`` are accesses of the whole fleet per second."""

    seed: int
    rule: str
    n: int
    horizon: float
    initial_angles: tuple[float, ...]
    winding: int
    degenerate: bool
    converged: bool
    t_c: float
    accesses_before: int
    accesses_after: int
    measurements: int
    dwell_binds: int
    min_interval: float
    events: int
    final_angle_error: float
    winding_initial: int = 1
    waves: int = 0

    @property
    def order_changed(self) -> bool:
        """Whether the ring's winding changed on the way (an agent passed its neighbour);
        ``winding`` is the final one, which t_c and the final error are judged against."""
        return self.winding != self.winding_initial

    @property
    def accesses_total(self) -> int:
        return self.accesses_before + self.accesses_after

    @property
    def freq_total_hz(self) -> float:
        """All accesses over [0, T] divided by T."""
        return self.accesses_total / self.horizon

    @property
    def freq_before_hz(self) -> float:
        """Accesses before t_c divided by t_c (what the paper calls the total frequency)."""
        return self.accesses_before / self.t_c if self.converged and self.t_c > 0 else math.nan

    @property
    def freq_after_hz(self) -> float:
        """Accesses after t_c divided by T - t_c."""
        if not self.converged or self.t_c >= self.horizon:
            return math.nan
        return self.accesses_after / (self.horizon - self.t_c)

    def as_dict(self) -> dict[str, object]:
        d = asdict(self)
        d["initial_angles"] = list(self.initial_angles)
        d.update(
            accesses_total=self.accesses_total,
            freq_total_hz=self.freq_total_hz,
            freq_before_hz=self.freq_before_hz,
            freq_after_hz=self.freq_after_hz,
        )
        return d


def closest_pair(ys: Sequence[tuple[float, float]]) -> tuple[int, int, float]:
    """(i, k, distance [m]) of the two vehicles closest to each other, agents numbered from 1."""
    pairs = itertools.combinations(range(len(ys)), 2)
    return min(((a + 1, b + 1, math.dist(ys[a], ys[b])) for a, b in pairs), key=lambda x: x[2])


def winding_number(betas: list[float] | tuple[float, ...]) -> int:
    """m with Σβ_i = 2πm."""
    return round(sum(betas) / (2.0 * math.pi))


def is_converged(betas: list[float], beta_target: float, tol: float = CONVERGENCE_TOL) -> bool:
    return all(abs(b - beta_target) <= tol * beta_target for b in betas)
