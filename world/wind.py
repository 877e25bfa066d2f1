"""Wind at a vehicle: a steady wind plus seeded gusts (docs/VEHICLES.md, "Wind").

Each horizontal gust component is a first-order Gauss-Markov process (the longitudinal Dryden
component, ``tau = L / V``), exactly discretised over a step ``dt``::

    g_{k+1} = phi g_k + sigma sqrt(1 - phi^2) n_k,   phi = exp(-dt / tau),   n_k ~ N(0, 1)

Velocities [m/s] in the world frame (ENU); every draw comes from the generator handed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from world.numbers import check_number

Vec3 = tuple[float, float, float]

_BLOCK = 512  # normal draws taken from the generator at a time (the sequence is unchanged)


@dataclass(frozen=True, slots=True)
class WindParams:
    """Steady wind ``speed`` [m/s] blowing toward ``direction`` [rad; world frame, counter-
    clockwise from +x = east], gusts of standard deviation ``gust_std`` [m/s] per horizontal
    component with correlation time ``gust_tau`` [s]; ``seed`` feeds the gust generator."""

    speed: float = 0.0
    direction: float = 0.0
    gust_std: float = 0.0
    gust_tau: float = 2.0
    seed: int = 0

    def __post_init__(self) -> None:
        check_number("WindParams", "speed", self.speed, zero=True)
        check_number("WindParams", "gust_std", self.gust_std, zero=True)
        check_number("WindParams", "gust_tau", self.gust_tau)
        if not math.isfinite(self.direction):
            got = self.direction
            raise ValueError(f"WindParams.direction: expected a finite number, got {got!r}")

    @property
    def enabled(self) -> bool:
        """Whether there is any wind at all."""
        return self.speed > 0.0 or self.gust_std > 0.0

    @property
    def steady(self) -> Vec3:
        """The steady wind [m/s; world ENU]."""
        return (self.speed * math.cos(self.direction), self.speed * math.sin(self.direction), 0.0)


class Wind:
    """One vehicle's wind: :meth:`step` returns the wind over the next step of ``dt`` [s]."""

    def __init__(self, params: WindParams, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._normals = np.empty(0)
        self._next = 0
        s = params.gust_std
        self.gust = (s * self._normal(), s * self._normal())  # stationary from the start
        self._dt = math.nan
        self._phi = self._scale = 0.0

    @classmethod
    def seeded(cls, params: WindParams, stream: int = 0) -> Wind:
        """A wind whose generator is ``default_rng([params.seed, stream])`` (e.g. the agent id),
        so vehicles of one fleet get independent, reproducible gusts."""
        return cls(params, np.random.default_rng([params.seed, stream]))

    def _normal(self) -> float:
        if self._next >= len(self._normals):
            self._normals = self._rng.standard_normal(_BLOCK)
            self._next = 0
        value = float(self._normals[self._next])
        self._next += 1
        return value

    def step(self, dt: float) -> Vec3:
        """Advance the gusts by ``dt`` [s]; the wind [m/s; world ENU] held over that step."""
        p = self.params
        wx, wy, _ = p.steady
        if p.gust_std == 0.0:
            return (wx, wy, 0.0)
        if dt != self._dt:  # the world steps at one rate: computed once
            self._dt = dt
            self._phi = math.exp(-dt / p.gust_tau)
            self._scale = p.gust_std * math.sqrt(1.0 - self._phi * self._phi)
        gx, gy = self.gust
        phi, scale = self._phi, self._scale
        self.gust = (phi * gx + scale * self._normal(), phi * gy + scale * self._normal())
        return (wx + self.gust[0], wy + self.gust[1], 0.0)
