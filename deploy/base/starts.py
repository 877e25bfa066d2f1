"""Seeded starting positions of a fleet, shared by the simulator and the launcher.

Every draw comes from the ``numpy.random.Generator`` the caller passes, so the starts are a
function of the seed.  Positions in metres, world frame; angles counterclockwise from +x.
"""

from __future__ import annotations

import math

import numpy as np

from agent.core.geometry import TWO_PI, Vec


def on_circle_angles(rng: np.random.Generator, n: int, sort: bool = True) -> np.ndarray:
    """Section VII-A initial conditions: N i.i.d. uniform angles on the circle [rad].

    ``sort=True`` numbers the agents counterclockwise (Σβ_i = 2π, the paper's Figs. 2-3);
    ``sort=False`` keeps the draw order (Σβ_i = 2πm, m ≥ 1).
    """
    theta = rng.uniform(0.0, TWO_PI, size=n)
    return np.sort(theta) if sort else theta


def positions_from_angles(target: Vec, radius: float, theta: np.ndarray) -> tuple[Vec, ...]:
    return tuple(
        (target[0] + radius * math.cos(a), target[1] + radius * math.sin(a)) for a in theta
    )


def off_circle_positions(
    rng: np.random.Generator, target: Vec, n: int, r_min: float, r_max: float
) -> tuple[Vec, ...]:
    """Section VII-B: agents start away from the circle, at radii in [r_min, r_max] and
    uniform angles (numbered counterclockwise)."""
    theta = np.sort(rng.uniform(0.0, TWO_PI, size=n))
    r = rng.uniform(r_min, r_max, size=n)
    return tuple(
        (target[0] + ri * math.cos(a), target[1] + ri * math.sin(a))
        for ri, a in zip(r, theta, strict=True)
    )
