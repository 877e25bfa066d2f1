"""Planar geometry and the notation of Section II.

All vectors are 2-tuples of floats in the world frame (x east, y north) [m or unitless].
Angles are radians.
"""

from __future__ import annotations

import math

Vec = tuple[float, float]

TWO_PI = 2.0 * math.pi


def wrap_2pi(theta: float) -> float:
    """Angle modulo 2π, in [0, 2π)."""
    w = math.fmod(theta, TWO_PI)
    if w < 0.0:
        w += TWO_PI
    # fmod of a value just below 0 can round to exactly 2π.
    return 0.0 if w >= TWO_PI else w


def wrap_pi(theta: float) -> float:
    """Angle wrapped to (-π, π]."""
    w = wrap_2pi(theta)
    return w - TWO_PI if w > math.pi else w


def heading(u: Vec) -> float:
    """Direction angle of ``u`` measured counterclockwise from the x axis, in (-π, π]."""
    return math.atan2(u[1], u[0])


def angle_ccw(u: Vec, v: Vec) -> float:
    """∠(u, v): the angle from ``u`` to ``v`` counterclockwise, in [0, 2π) (Section II)."""
    return wrap_2pi(heading(v) - heading(u))


def rot(u: Vec, theta: float) -> Vec:
    """rot(u, θ): ``u`` rotated by θ counterclockwise (Section II)."""
    c, s = math.cos(theta), math.sin(theta)
    return (c * u[0] - s * u[1], s * u[0] + c * u[1])


def perp(u: Vec) -> Vec:
    """u⊥ = rot(u, -π/2) (Section II)."""
    return (u[1], -u[0])


def sub(u: Vec, v: Vec) -> Vec:
    return (u[0] - v[0], u[1] - v[1])


def normalized(u: Vec) -> Vec:
    n = math.hypot(u[0], u[1])
    if n == 0.0:
        raise ValueError("cannot normalise the zero vector")
    return (u[0] / n, u[1] / n)


def bearing(target: Vec, y: Vec) -> Vec:
    """φ = (x - y) / ‖x - y‖, eq. (6): unit vector from position ``y`` towards ``target``."""
    return normalized(sub(target, y))
