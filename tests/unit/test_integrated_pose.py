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


def test_the_correction_is_the_pose_error_over_its_time() -> None:
    p = IntegratedPose(10.0, 0.25, integral_time=2.0)
    assert p.correction() == (0.0, 0.0)  # nothing measured yet
    p.at(0.0, (0.0, 0.0))
    p.hold((0.1, 0.0))
    y = p.at(1.0, (0.04, 0.02))  # the vehicle 6 cm short of the integral, 2 cm to its left
    assert p.correction() == pytest.approx(((y[0] - 0.04) / 2.0, (y[1] - 0.02) / 2.0))
    assert p.correction()[0] > 0.0 > p.correction()[1]  # back toward the integral
    off = IntegratedPose(10.0, 0.25)
    off.at(0.0, (0.0, 0.0))
    off.hold((0.1, 0.0))
    off.at(1.0, (0.04, 0.02))
    assert off.correction() == (0.0, 0.0)


def _tracking_error_amplitude(integral_time: float, omega: float) -> float:
    """A vehicle that holds its goal (the integral of the commands) exactly, displaced by a
    disturbance ``0.05 sin(ω t)`` [m]: the amplitude of its error from the integral of the law's
    velocity, the correction added to the commands as the shell adds it."""
    p, dt, u = IntegratedPose(10.0, 0.25, integral_time), 0.01, (0.3, 0.0)
    goal = (0.0, 0.0)
    p.at(0.0, goal)
    peak = 0.0
    for k in range(1, 12001):  # 120 s: the last 30 s after the transients died out
        c = p.correction()
        p.hold(u)
        goal = (goal[0] + (u[0] + c[0]) * dt, goal[1] + (u[1] + c[1]) * dt)
        t = k * dt
        measured = (goal[0] + 0.05 * math.sin(omega * t), goal[1])
        p.at(t, measured)
        if t > 90.0:
            peak = max(peak, abs(measured[0] - u[0] * t))
    return peak


@pytest.mark.parametrize("integral_time", [1.0, 2.0])
def test_the_correction_attenuates_the_error_as_its_loop_says(integral_time: float) -> None:
    # the error from the integral is the disturbance over 1 + T / ((1 + s T) T_c) at ω*
    omega, tc = 0.33, 10.0
    loop = tc / ((1.0 + 1j * omega * tc) * integral_time)
    want = 0.05 / abs(1.0 + loop)
    assert _tracking_error_amplitude(integral_time, omega) == pytest.approx(want, rel=0.02)
    assert _tracking_error_amplitude(0.0, omega) == pytest.approx(0.05, rel=0.01)


def test_a_negative_integral_time_is_refused() -> None:
    with pytest.raises(ValueError, match="integral_time"):
        IntegratedPose(10.0, 0.25, -1.0)
