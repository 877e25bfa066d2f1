"""Unit tests of the multicopter model (world.multicopter through world.vehicle.step), the wind
(world.wind) and the PX4 telemetry helpers (world.px4_telemetry): step responses against the
analytic first-order lag, the acceleration, jerk and speed limits, wind rejection, seeded
gusts and their statistics, the map projection and the attitude of a thrust vector."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from world.multicopter import G, MulticopterParams
from world.px4_telemetry import (
    EARTH_RADIUS_M,
    MESSAGE_IDS,
    Home,
    local_to_global,
    stream_rates,
    tilt_from_acceleration,
)
from world.vehicle import (
    LandSetpoint,
    PositionSetpoint,
    VehicleParams,
    VehicleState,
    VelocitySetpoint,
    command_velocity,
    is_landed,
    step,
)
from world.wind import Wind, WindParams

DT = 0.005  # the world's 200 Hz
MC = MulticopterParams()
HOVER = VehicleState((0.0, 0.0, 1.0))


def params(**kw: float) -> VehicleParams:
    return VehicleParams(model="multicopter", multicopter=replace(MC, **kw))


def fly(v_sp, seconds, p, state=HOVER, wind=None):
    """States after each step of ``seconds`` tracking ``v_sp`` [m/s; ENU]."""
    out = []
    for _ in range(round(seconds / DT)):
        w = wind.step(DT) if wind is not None else (0.0, 0.0, 0.0)
        state = step(state, VelocitySetpoint(v_sp), DT, p, w)
        out.append(state)
    return out


def series(states, attr, axis=0):
    return np.array([getattr(s, attr)[axis] for s in states])


# --- the velocity loop: lag, limits ------------------------------------------------------


def test_without_shaping_integrator_or_drag_the_loop_is_a_first_order_lag():
    """acc_hor = jerk = inf, ki = drag = 0: v(t) = v_sp (1 - exp(-t / tau)), cross-checked
    against the closed form at every step (semi-implicit Euler at 200 Hz: < 0.5 %)."""
    p = params(acc_hor=math.inf, jerk=math.inf, ki_xy=0.0, drag=0.0)
    states = fly((2.0, 0.0, 0.0), 3.0, p)
    t = DT * np.arange(1, len(states) + 1)
    exact = 2.0 * (1.0 - np.exp(-t / MC.tau_xy))
    assert np.max(np.abs(series(states, "velocity") - exact)) < 0.01
    i_tau = round(MC.tau_xy / DT) - 1
    assert states[i_tau].velocity[0] == pytest.approx(2.0 * (1 - math.exp(-1)), rel=0.01)


def test_step_response_respects_the_acceleration_and_jerk_limits():
    """PX4's defaults: the shaped reference keeps |a| <= MPC_ACC_HOR and |jerk| <=
    MPC_JERK_AUTO at every step, and so does the vehicle (the lag only smooths it); it lags
    the reference and settles on the setpoint (the integrator cancels the drag)."""
    states = fly((3.0, 0.0, 0.0), 12.0, params())
    a_ref = series([s.loop for s in states], "a_ref")
    assert np.max(np.abs(a_ref)) <= MC.acc_hor + 1e-9
    assert np.max(np.abs(np.diff(a_ref))) / DT <= MC.jerk * (1 + 1e-6)
    v = series(states, "velocity")
    a = np.diff(v) / DT
    jerk = np.diff(a) / DT
    assert 0.5 * MC.acc_hor < np.max(a) <= MC.acc_hor
    assert np.max(np.abs(jerk)) <= MC.jerk
    v_ref = series([s.loop for s in states], "v_ref")
    rising = a_ref > 0.0
    assert np.all(v[rising] < v_ref[rising])  # behind its reference while that accelerates
    t63 = DT * np.argmax(v >= 0.632 * 3.0)
    # the jerk-limited ramp alone reaches 63 % after ~1.2 s; with the lag it is later
    assert 1.3 < t63 < 2.5, t63
    assert v[-1] == pytest.approx(3.0, rel=0.01)
    assert np.max(v) < 3.0 * 1.05  # a little overshoot from the integrator, as on PX4


def test_speed_limits_clip_the_setpoint():
    p = params(v_max_xy=1.0, v_max_down=0.5)
    end = fly((3.0, 4.0, -2.0), 15.0, p, state=VehicleState((0.0, 0.0, 100.0)))[-1]
    assert math.hypot(*end.velocity[:2]) == pytest.approx(1.0, rel=0.01)
    assert end.velocity[0] / end.velocity[1] == pytest.approx(0.75, rel=1e-3)  # same direction
    assert end.velocity[2] == pytest.approx(-0.5, rel=0.01)


def test_the_tilt_limit_bounds_the_thrust_acceleration():
    p = params(acc_hor=math.inf, jerk=math.inf, tilt_max_deg=10.0)
    states = fly((5.0, 0.0, 0.0), 1.0, p)
    a_cmd = np.array([math.hypot(*s.loop.a_cmd[:2]) for s in states])
    assert np.max(a_cmd) == pytest.approx(G * math.tan(math.radians(10.0)), rel=1e-9)


def test_a_velocity_held_for_a_time_moves_the_vehicle_that_far():
    """0.5 m/s north for 3 s, then 0: the lag delays the motion but loses none of it."""
    moving = fly((0.0, 0.5, 0.0), 3.0, params())
    end = fly((0.0, 0.0, 0.0), 8.0, params(), state=moving[-1])[-1]
    assert end.position[1] == pytest.approx(1.5, rel=0.03)
    assert abs(end.position[0]) < 1e-9 and end.position[2] == pytest.approx(1.0, abs=1e-3)


# --- wind ------------------------------------------------------------------------------------


def test_steady_wind_is_rejected_by_the_integrator():
    wind = Wind.seeded(WindParams(speed=3.0, direction=0.0), 1)  # toward east
    states = fly((0.0, 0.0, 0.0), 30.0, params(), wind=wind)
    vx = series(states, "velocity")
    assert np.max(vx) > 0.1  # blown downwind at first ...
    assert abs(vx[-1]) < 0.01  # ... then held (PX4's MPC_XY_VEL_I_ACC)
    calm = fly((0.0, 0.0, 0.0), 30.0, params(drag=0.0), wind=Wind.seeded(WindParams(3.0), 1))
    assert np.max(np.abs(series(calm, "velocity"))) == 0.0  # no drag: the wind has no hold


def test_gusts_are_seeded_and_reproducible():
    gusty = WindParams(gust_std=0.8, gust_tau=1.0, seed=7)
    a = [Wind.seeded(gusty, 3).step(DT) for _ in range(5)]
    w1, w2, w3 = Wind.seeded(gusty, 3), Wind.seeded(gusty, 3), Wind.seeded(gusty, 4)
    s1 = [w1.step(DT) for _ in range(400)]
    assert s1 == [w2.step(DT) for _ in range(400)]
    assert s1 != [w3.step(DT) for _ in range(400)]  # another agent, other gusts
    assert len(set(a)) == 1  # a fresh wind starts from the same stationary draw
    one = fly((0.0, 0.0, 0.0), 5.0, params(), wind=Wind.seeded(gusty, 3))
    two = fly((0.0, 0.0, 0.0), 5.0, params(), wind=Wind.seeded(gusty, 3))
    assert one[-1] == two[-1] and one[-1].position != HOVER.position  # the gusts move it


def test_gust_statistics_are_the_gauss_markov_ones():
    """Stationary std ``gust_std`` and autocorrelation exp(-1) at a lag of ``gust_tau``, plus
    the steady wind as the mean (200 s at 200 Hz, tau = 0.2 s: ~1000 correlation times)."""
    p = WindParams(speed=1.0, direction=math.pi / 2, gust_std=0.5, gust_tau=0.2, seed=1)
    wind = Wind.seeded(p, 0)
    w = np.array([wind.step(DT) for _ in range(40_000)])
    assert w[:, 0].mean() == pytest.approx(0.0, abs=0.05)
    assert w[:, 1].mean() == pytest.approx(1.0, abs=0.05)  # toward north
    assert np.all(w[:, 2] == 0.0)
    g = w[:, 0]
    assert g.std() == pytest.approx(0.5, rel=0.08)
    lag = round(p.gust_tau / DT)
    rho = np.corrcoef(g[:-lag], g[lag:])[0, 1]
    assert rho == pytest.approx(math.exp(-1.0), abs=0.06)


def test_landing_in_gusts_touches_down_and_stays():
    gusty = Wind.seeded(WindParams(speed=2.0, gust_std=0.5, gust_tau=1.0), 2)
    state, p = VehicleState((0.0, 0.0, 0.6)), params()
    sp = LandSetpoint((0.0, 0.0))
    for _ in range(round(6.0 / DT)):
        state = step(state, sp, DT, VehicleParams(model="multicopter"), gusty.step(DT))
    assert is_landed(state) and state.position[2] == 0.0
    assert math.hypot(*state.position[:2]) < 0.5 and p.model == "multicopter"


def test_position_setpoints_use_px4s_horizontal_position_gain():
    # MPC_XY_P = 0.95 horizontally, the vehicle's kp_pos (1) vertically; the feed-forward adds
    # on top of both
    assert MC.kp_xy == 0.95
    state = VehicleState((0.9, 2.0, 0.8))
    sp = PositionSetpoint((1.0, 2.0, 1.0), (0.3, -0.2, 0.0))
    v = command_velocity(state, sp, params())
    assert v == pytest.approx((0.3 + 0.095, -0.2, 0.2))
    stiff = command_velocity(state, sp, params(kp_xy=2.0))
    assert stiff == pytest.approx((0.3 + 0.2, -0.2, 0.2))


# --- parameters --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"tau_xy": 0.0}, "tau_xy"),
        ({"jerk": -1.0}, "jerk"),
        ({"drag": -0.1}, "drag"),
        ({"tau_z": math.inf}, "tau_z"),
        ({"tilt_max_deg": 90.0}, "tilt_max_deg"),
        ({"kp_xy": 0.0}, "kp_xy"),
    ],
)
def test_bad_multicopter_parameters_raise_naming_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        MulticopterParams(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"speed": -1.0}, "speed"), ({"gust_tau": 0.0}, "gust_tau"), ({"direction": math.nan}, "dir")],
)
def test_bad_wind_parameters_raise_naming_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        WindParams(**kwargs)


# --- PX4 telemetry helpers -----------------------------------------------------------------------


def test_local_to_global_is_the_azimuthal_equidistant_projection():
    home = Home()
    assert local_to_global(home, 0.0, 0.0) == (home.lat_deg, home.lon_deg)
    lat, lon = local_to_global(home, 1000.0, 0.0)
    assert lat - home.lat_deg == pytest.approx(math.degrees(1000.0 / EARTH_RADIUS_M), rel=1e-9)
    assert lon == pytest.approx(home.lon_deg, abs=1e-12)
    lat, lon = local_to_global(home, 0.0, 1000.0)
    east_deg = math.degrees(1000.0 / (EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))))
    assert lon - home.lon_deg == pytest.approx(east_deg, rel=1e-6)
    with pytest.raises(ValueError, match="latitude"):
        Home(lat_deg=95.0)


def test_tilt_of_a_thrust_acceleration():
    assert tilt_from_acceleration((0.0, 0.0, 0.0)) == (0.0, 0.0)
    roll, pitch = tilt_from_acceleration((0.0, G, 0.0))  # north at g: nose down 45 deg
    assert (roll, pitch) == pytest.approx((0.0, -math.pi / 4), abs=1e-12)
    roll, pitch = tilt_from_acceleration((G, 0.0, 0.0))  # east at g: right roll 45 deg
    assert (roll, pitch) == pytest.approx((math.pi / 4, 0.0), abs=1e-12)


def test_stream_tables_are_pxs_and_checked():
    onboard = stream_rates("onboard")
    assert onboard[MESSAGE_IDS["ATTITUDE"]] == 100.0
    assert onboard[MESSAGE_IDS["LOCAL_POSITION_NED"]] == 30.0
    assert stream_rates("fleet") == {0: 1.0, 32: 50.0}
    with pytest.raises(ValueError, match="'sitl'"):
        stream_rates("sitl")
