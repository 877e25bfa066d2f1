"""The emulated bearing sensor (pure): eq. (6), ``phi_i = (x - y_i) / ||x - y_i||`` (planar,
world ENU), rotated by an angle from N(0, noise_std_rad^2) [rad].  Each agent has its own
generator (:func:`bearing_rng`), so its noise does not depend on the order agents ask in."""

from __future__ import annotations

import math

import numpy as np

from agent.core.geometry import Vec, rot
from deploy.base.linkmodel import link_rng

RNG_STREAM = 1001  # Stream tag of the bearing generators; distinct from the mocap and link streams.

MIN_RANGE_M = 1e-9  # Below this distance [m] to the target the bearing is undefined.


class UndefinedBearing(ValueError):
    """The vehicle is (numerically) at the target: eq. (6) has no direction."""


def bearing_rng(seed: int, agent: int) -> np.random.Generator:
    """The generator of agent ``agent``'s sensor, derived from the run's ``seed``."""
    return link_rng(seed, RNG_STREAM, agent)


def true_bearing(target: Vec, y: Vec) -> Vec:
    """``phi = (x - y) / ||x - y||``, eq. (6); raises :class:`UndefinedBearing` at the target."""
    dx, dy = target[0] - y[0], target[1] - y[1]
    r = math.hypot(dx, dy)
    if not r > MIN_RANGE_M:
        raise UndefinedBearing(f"position {y} is within {MIN_RANGE_M} m of the target {target}")
    return (dx / r, dy / r)


def measure(target: Vec, y: Vec, noise_std_rad: float, rng: np.random.Generator) -> Vec:
    """A noisy bearing: eq. (6) rotated by one N(0, noise_std_rad^2) draw [rad]."""
    if not (math.isfinite(noise_std_rad) and noise_std_rad >= 0.0):
        raise ValueError(f"noise_std_rad = {noise_std_rad!r}: expected a finite number >= 0")
    phi = true_bearing(target, y)
    if noise_std_rad == 0.0:
        return phi
    return rot(phi, float(rng.normal(0.0, noise_std_rad)))
