"""Run records and the paper's metrics (Section VII-A).

t_c: the first access with every |β_i - 2πm/N| ≤ 1 % of 2πm/N, m the final winding (Σβ_i = 2πm;
gcd(m, N) > 1 makes agents coincide: ``degenerate``).  ``waves``: the usual number of access
waves running down the ring after t_c (eq. (12) couples k to k + 1).  With agents leaving and
joining (``Scenario.membership``), N is N_live, the agents in the plane at the end, and angles
of agents out of the plane are NaN (``live``, ``spacing_error``).
"""

import itertools
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Self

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
        """Whether an agent passed its neighbour (``winding`` is the final winding)."""
        return self.winding != self.winding_initial

    @property
    def accesses_total(self) -> int:
        return self.accesses_before + self.accesses_after

    @property
    def freq_total_hz(self) -> float:
        return self.accesses_total / self.horizon

    @property
    def freq_before_hz(self) -> float:
        """Accesses before t_c divided by t_c (what the paper calls the total frequency)."""
        return self.accesses_before / self.t_c if self.converged and self.t_c > 0 else math.nan

    @property
    def freq_after_hz(self) -> float:
        if not self.converged or self.t_c >= self.horizon:
            return math.nan
        return self.accesses_after / (self.horizon - self.t_c)

    @classmethod
    def from_stats(
        cls, seed: int, rule: str, horizon: float, angles: Sequence[float], st: Sequence[float]
    ) -> Self:
        """The record of a run from its initial angles and its stats (``fast.STATS``)."""
        t_c, m, n = float(st[0]), int(st[8]), len(angles)
        return cls(
            seed=seed,
            rule=rule,
            n=n,
            horizon=horizon,
            initial_angles=tuple(float(a) for a in angles),
            winding=m,
            degenerate=math.gcd(m, n) > 1,
            converged=not math.isnan(t_c),
            t_c=t_c,
            accesses_before=int(st[1]),
            accesses_after=int(st[2]),
            measurements=int(st[3]),
            dwell_binds=int(st[4]),
            min_interval=float(st[5]),
            events=int(st[6]),
            final_angle_error=float(st[7]),
            winding_initial=int(st[9]),
            waves=int(st[10]),
        )

    def as_dict(self) -> dict[str, object]:
        derived = ("accesses_total", "freq_total_hz", "freq_before_hz", "freq_after_hz")
        d = asdict(self) | {k: getattr(self, k) for k in derived}
        return d | {"initial_angles": list(self.initial_angles)}


def closest_pair(ys: Sequence[tuple[float, float]]) -> tuple[int, int, float]:
    """(i, k, distance [m]) of the two vehicles closest to each other, agents numbered from 1."""
    pairs = itertools.combinations(range(len(ys)), 2)
    return min(((a + 1, b + 1, math.dist(ys[a], ys[b])) for a, b in pairs), key=lambda x: x[2])


def winding_number(betas: list[float] | tuple[float, ...]) -> int:
    """m with Σβ_i = 2πm."""
    return round(sum(betas) / (2.0 * math.pi))


def live(betas: Sequence[float]) -> list[float]:
    """The angles of the agents in the plane: ``betas`` without its NaNs (agents that left)."""
    return [b for b in betas if not math.isnan(b)]


def spacing_error(betas: Sequence[float]) -> tuple[float, float]:
    """(max_i |β_i - 2πm/N_live| [rad], the same relative to 2πm/N_live) over the agents in the
    plane, m their winding (Σβ_i = 2πm): how far they are from the regular polygon of N_live."""
    b = live(betas)
    m = winding_number(b)
    target = 2.0 * math.pi * m / len(b)
    err = max(abs(x - target) for x in b)
    return err, err / target if target > 0.0 else math.inf
