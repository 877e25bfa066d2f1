"""How noisy an agent's own poses are, from the poses alone, for Rule C's dead band (C5').

σ_y is estimated from the residual of each pose against the straight line through its two
neighbours in time: for white noise of std σ per axis it has variance σ² (1 + a² + b²), a and
b the interpolation weights; the circle's curvature adds only ω² D* Δt² / 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agent.core.geometry import Vec

WEIGHT = 0.005  # the weight of each new residual (1/WEIGHT ≈ the number of poses averaged)
MAX_GAP_S = 0.05  # a triple of poses spanning more [s] is skipped: a dropout, not a line


@dataclass(slots=True)
class PoseNoise:
    """An exponentially weighted estimate of the std of the pose noise per axis [m]."""

    _prev: tuple[float, Vec] | None = None
    _last: tuple[float, Vec] | None = None
    _var: float = 0.0  # EWMA of the normalised squared residual per axis [m²]
    _count: int = 0

    def add(self, t: float, y: Vec) -> None:
        """A pose y [m] taken at t [s]; poses must come in time order (others are ignored)."""
        last = self._last
        if last is not None and t <= last[0]:
            return
        prev, self._prev, self._last = self._prev, last, (t, y)
        if prev is None or last is None or t - prev[0] > MAX_GAP_S:
            return
        (t0, y0), (t1, y1) = prev, last
        a, b = (t - t1) / (t - t0), (t1 - t0) / (t - t0)  # y1 ≈ a y0 + b y
        rx = y1[0] - (a * y0[0] + b * y[0])
        ry = y1[1] - (a * y0[1] + b * y[1])
        sample = 0.5 * (rx * rx + ry * ry) / (1.0 + a * a + b * b)
        self._count += 1
        w = max(WEIGHT, 1.0 / self._count)  # a plain mean until 1/WEIGHT samples
        self._var += w * (sample - self._var)

    @property
    def std(self) -> float:
        """σ_y [m]; 0 before the first triple."""
        return math.sqrt(self._var)

    @property
    def samples(self) -> int:
        return self._count
