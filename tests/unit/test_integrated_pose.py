"""agent/tracking.py: the pose the law runs on under position + feed-forward setpoints."""

from __future__ import annotations

import math

import pytest

from agent.tracking import IntegratedPose


def test_the_first_pose_and_a_reset_start_at_the_measured_one() -> None:
    p = IntegratedPose(10.0, 0.25)
    assert p.at(0.0, (1.0, 2.0)) == (1.0, 2.0)
    p.hold((0.1, 0.0))
    p.reset()
    assert p.at(1.0, (3.0, 4.0)) == (3.0, 4.0)


def test_a_vehicle_that_flies_the_law_is_where_the_integral_says() -> None:
    # measured = the integral of the held velocity: no pull, no bias
    p, u, dt = IntegratedPose(10.0, 0.25), (0.2, -0.1), 0.01
    y = p.at(0.0, (0.0, 0.0))
    for k in range(1, 1001):
        p.hold(u)
        y = p.at(k * dt, (u[0] * k * dt, u[1] * k * dt))
    assert y == pytest.approx((2.0, -1.0), abs=1e-9)


def test_a_displacement_is_followed_with_the_time_constant() -> None:
    # a gust leaves the vehicle 5 cm off the integral: the pose follows it as 1 - e^(-t/T)
    p, dt, tc = IntegratedPose(2.0, 0.25), 0.01, 2.0
    p.at(0.0, (0.0, 0.0))
    y = (0.0, 0.0)
    for k in range(1, 201):
        y = p.at(k * dt, (0.05, 0.0))
    assert y[0] == pytest.approx(0.05 * (1.0 - math.exp(-2.0 / tc)), rel=0.01)


def test_a_held_vehicle_leaves_the_pose_no_farther_than_the_bound() -> None:
    # the stream is held (the vehicle stands still) while the law's velocity is integrated
    p, dt = IntegratedPose(10.0, 0.25), 0.01
    p.at(0.0, (0.0, 0.0))
    for k in range(1, 3001):
        p.hold((0.33, 0.0))
        y = p.at(k * dt, (0.0, 0.0))
        assert math.hypot(*y) <= 0.25 + 1e-12
    assert math.hypot(*y) == pytest.approx(0.25)


@pytest.mark.parametrize("args", [(0.0, 0.25), (10.0, 0.0), (-1.0, 1.0)])
def test_bad_parameters_are_refused(args: tuple[float, float]) -> None:
    with pytest.raises(ValueError, match="expected > 0"):
        IntegratedPose(*args)
