"""Unit tests of world.vehicle: exactness against analytic responses, limits, setpoint kinds."""

from __future__ import annotations

import math

import pytest

from world.vehicle import (
    HoldSetpoint,
    IdleSetpoint,
    LandSetpoint,
    PositionSetpoint,
    VehicleParams,
    VehicleState,
    VelocitySetpoint,
    hold_here,
    is_landed,
    land_here,
    step,
)

SI = VehicleParams(model="single_integrator")
SO = VehicleParams(model="second_order")  # tau_v 0.15 s, a_max 4 m/s^2, v_max 5 m/s


def run(state, setpoint, dt, n, params):
    for _ in range(n):
        state = step(state, setpoint, dt, params)
    return state


def norm(v):
    return math.sqrt(sum(c * c for c in v))


# --- single integrator: eq. (4) -----------------------------------------------------------


@pytest.mark.parametrize(
    ("v", "dt", "n"),
    [
        ((0.5, 0.0, 0.0), 0.005, 400),
        ((-1.0, 2.0, 0.0), 0.004, 250),
        ((0.3, -0.4, 0.2), 0.01, 100),
        ((7.0, 0.0, 0.0), 0.005, 200),  # no speed limit on eq. (4)
    ],
)
def test_single_integrator_velocity_is_exact(v, dt, n):
    p0 = (1.0, -2.0, 1.0)
    s = run(VehicleState(p0), VelocitySetpoint(v), dt, n, SI)
    T = dt * n
    assert s.velocity == pytest.approx(v, abs=0)
    assert s.position == pytest.approx(
        tuple(a + b * T for a, b in zip(p0, v, strict=True)), abs=1e-9
    )


def test_single_integrator_position_loop_matches_saturated_then_exponential():
    # kp = 1 /s, v_max_pos = 2 m/s, 10 m away: 2 m/s until 2 m are left (t = 4 s), then
    # d(t) = 2 exp(-(t - 4)).
    p0 = (0.0, 0.0, 1.0)
    sp = PositionSetpoint((10.0, 0.0, 1.0))
    dt = 0.007  # does not divide the switch time
    for t_end, dist in [(3.003, 10.0 - 2.0 * 3.003), (5.005, 2.0 * math.exp(-1.005))]:
        n = round(t_end / dt)
        s = run(VehicleState(p0), sp, dt, n, SI)
        assert 10.0 - s.position[0] == pytest.approx(dist, abs=1e-9)
        assert s.position[1:] == pytest.approx((0.0, 1.0), abs=1e-12)
        assert norm(s.velocity) <= SI.v_max_pos + 1e-12


# --- second order: analytic first-order response ------------------------------------------


def first_order_analytic(c, t, tau, a_max):
    """Velocity and displacement of v' = sat_a((c - v)/tau) from rest, scalar c > 0."""
    if c <= a_max * tau:
        e = math.exp(-t / tau)
        return c * (1 - e), c * (t - tau * (1 - e))
    t_s = (c - a_max * tau) / a_max
    if t <= t_s:
        return a_max * t, 0.5 * a_max * t * t
    v_s, p_s = a_max * t_s, 0.5 * a_max * t_s * t_s
    r = t - t_s
    e = math.exp(-r / tau)
    err = c - v_s
    return c - err * e, p_s + c * r - err * tau * (1 - e)


@pytest.mark.parametrize(
    ("c", "dt"),
    [
        (0.5, 0.005),  # linear: |c| < a_max tau = 0.6 m/s
        (0.5, 0.0037),
        (3.0, 0.005),  # saturated ramp for 0.6 s, then exponential
        (3.0, 0.0071),  # switch time inside a step
        (4.9, 0.004),
    ],
)
def test_second_order_matches_analytic_response(c, dt):
    direction = (0.6, 0.8, 0.0)
    sp = VelocitySetpoint(tuple(c * d for d in direction))
    s = VehicleState((0.0, 0.0, 2.0))
    t = 0.0
    for _ in range(round(1.5 / dt)):
        s = step(s, sp, dt, SO)
        t += dt
        v_ref, p_ref = first_order_analytic(c, t, SO.tau_v, SO.a_max)
        assert s.velocity == pytest.approx(tuple(v_ref * d for d in direction), abs=1e-9)
        assert s.position[:2] == pytest.approx(tuple(p_ref * d for d in direction[:2]), abs=1e-9)
    assert s.position[2] == pytest.approx(2.0, abs=1e-12)


def test_second_order_agrees_with_fine_euler_reference():
    """A second implementation: explicit Euler at dt = 1e-5 of the same saturated ODE."""
    c = (2.0, -1.0, 0.5)
    v, p, h = [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 1e-5
    for _ in range(round(1.0 / h)):
        e = [ci - vi for ci, vi in zip(c, v, strict=True)]
        a = [ei / SO.tau_v for ei in e]
        na = norm(a)
        if na > SO.a_max:
            a = [ai * SO.a_max / na for ai in a]
        p = [pi + h * vi for pi, vi in zip(p, v, strict=True)]
        v = [vi + h * ai for vi, ai in zip(v, a, strict=True)]
    s = run(VehicleState((0.0, 0.0, 1.0)), VelocitySetpoint(c), 0.005, 200, SO)
    assert s.velocity == pytest.approx(v, abs=1e-4)
    assert s.position == pytest.approx(p, abs=1e-4)


def test_second_order_limits_speed_and_acceleration():
    sp = VelocitySetpoint((20.0, 0.0, 0.0))
    s, dt = VehicleState((0.0, 0.0, 1.0)), 0.005
    for _ in range(600):
        s1 = step(s, sp, dt, SO)
        accel = norm(tuple((b - a) / dt for a, b in zip(s.velocity, s1.velocity, strict=True)))
        assert accel <= SO.a_max + 1e-9
        assert norm(s1.velocity) <= SO.v_max + 1e-9
        s = s1
    assert s.velocity[0] == pytest.approx(SO.v_max, abs=1e-5)


def test_second_order_position_loop_converges_without_overshoot():
    sp = PositionSetpoint((3.0, -4.0, 1.5))
    s, dt = VehicleState((0.0, 0.0, 1.0)), 0.005
    worst = 0.0
    for _ in range(round(12.0 / dt)):
        s = step(s, sp, dt, SO)
        # overshoot: progress past the target along the initial direction (0.6, -0.8)
        worst = max(worst, 0.6 * (s.position[0] - 3.0) - 0.8 * (s.position[1] + 4.0))
        assert norm(s.velocity) <= SO.v_max_pos + 1e-9
    assert s.position == pytest.approx(sp.position, abs=1e-3)
    assert worst < 1e-3


def test_second_order_position_loop_converges_with_step_size():
    sp = PositionSetpoint((2.0, 1.0, 1.0))
    a = run(VehicleState((0.0, 0.0, 1.0)), sp, 0.005, 400, SO)
    b = run(VehicleState((0.0, 0.0, 1.0)), sp, 0.001, 2000, SO)
    assert a.position == pytest.approx(b.position, abs=5e-3)


# --- hold / land / idle / ground ----------------------------------------------------------


@pytest.mark.parametrize("params", [SI, SO], ids=["single", "second"])
def test_hold_returns_to_and_keeps_latched_position(params):
    moving = VehicleState((1.0, 2.0, 1.0), (1.0, 0.5, 0.0))
    hold = hold_here(moving)
    assert hold == HoldSetpoint((1.0, 2.0, 1.0))
    s = run(moving, hold, 0.005, 2000, params)  # 10 s; slowest closed-loop pole -1.23 /s
    assert s.position == pytest.approx(hold.position, abs=1e-4)
    assert norm(s.velocity) < 1e-3


def test_single_integrator_hold_stops_instantly():
    moving = VehicleState((1.0, 2.0, 1.0), (1.0, 0.5, 0.0))
    s = step(moving, hold_here(moving), 0.005, SI)
    assert s == VehicleState((1.0, 2.0, 1.0), (0.0, 0.0, 0.0))


def test_single_integrator_land_descends_at_land_speed_then_stops():
    s0 = VehicleState((1.0, 2.0, 1.0))
    land = land_here(s0)
    assert land == LandSetpoint((1.0, 2.0))
    s = run(s0, land, 0.005, 200, SI)  # 1 s
    assert s.position == pytest.approx((1.0, 2.0, 0.5), abs=1e-9)
    assert s.velocity == pytest.approx((0.0, 0.0, -0.5), abs=1e-12)
    assert not is_landed(s)
    s = run(s, land, 0.005, 201, SI)  # just past 2 s
    assert s.position == pytest.approx((1.0, 2.0, 0.0), abs=1e-12)
    assert s.velocity == (0.0, 0.0, 0.0)
    assert is_landed(s)


def test_second_order_land_reaches_ground_and_is_detected():
    s = VehicleState((0.0, 0.0, 1.0), (0.5, 0.0, 0.0))
    land = land_here(s)
    t, dt = 0.0, 0.005
    while not is_landed(s):
        s = step(s, land, dt, SO)
        t += dt
        assert s.position[2] >= 0.0
        assert t < 3.0, "second-order landing from 1 m should take about 2 s"
    assert t > 1.9
    assert s.position[:2] == pytest.approx((0.0, 0.0), abs=0.1)


@pytest.mark.parametrize("params", [SI, SO], ids=["single", "second"])
def test_idle_does_not_move(params):
    s = VehicleState((1.0, 2.0, 3.0), (1.0, 1.0, 1.0))
    assert step(s, IdleSetpoint(), 0.005, params) == VehicleState((1.0, 2.0, 3.0))


@pytest.mark.parametrize("params", [SI, SO], ids=["single", "second"])
def test_ground_is_never_crossed(params):
    s = run(VehicleState((0.0, 0.0, 0.1)), VelocitySetpoint((0.0, 0.0, -1.0)), 0.005, 200, params)
    assert s.position[2] == 0.0
    assert s.velocity[2] == 0.0


# --- parameters ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"model": "unicycle"}, "model"),
        ({"tau_v": 0.0}, "tau_v"),
        ({"tau_v": math.inf}, "tau_v"),
        ({"a_max": -1.0}, "a_max"),
        ({"kp_pos": math.nan}, "kp_pos"),
        ({"land_speed": True}, "land_speed"),
    ],
)
def test_bad_parameters_raise_naming_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        VehicleParams(**kwargs)


def test_infinite_limits_are_allowed():
    p = VehicleParams(model="second_order", a_max=math.inf, v_max=math.inf)
    s = step(VehicleState((0.0, 0.0, 1.0)), VelocitySetpoint((1.0, 0.0, 0.0)), 0.15, p)
    assert s.velocity[0] == pytest.approx(1.0 - math.exp(-1.0), abs=1e-12)


def test_non_positive_dt_is_a_bug():
    with pytest.raises(ValueError, match="dt"):
        step(VehicleState((0.0, 0.0, 0.0)), IdleSetpoint(), 0.0, SI)
