"""agent.lead (the lead and gain matched to the vehicle's loop), the position setpoint's velocity
feed-forward (world.vehicle) and its MAVLink decoding (world.mavlink_vehicle)."""

from __future__ import annotations

import cmath
import dataclasses
import math
from types import SimpleNamespace

import pytest

from agent import lead
from deploy.base.config import load_config
from world import multicopter, vehicle
from world.mavlink_vehicle import decode_setpoint
from world.parts import vehicle_params


def with_mode(cfg, mode):  # type: ignore[no-untyped-def]
    radios = tuple(dataclasses.replace(r, mode=mode) for r in cfg.radios)
    return dataclasses.replace(cfg, radios=radios)


@pytest.mark.parametrize(
    ("model", "expected"),
    [("single_integrator", "velocity"), ("second_order", "velocity"),
     ("multicopter", "position_velocity")],
)  # fmt: skip
def test_auto_mode_feeds_forward_on_multicopters_only(model: str, expected: str) -> None:
    cfg = load_config(None, {"vehicles.model": model})
    assert cfg.radios[0].mode == "auto" and cfg.setpoint_mode(1) == expected
    assert with_mode(cfg, "velocity").setpoint_mode(1) == "velocity"
    mixed = load_config(None, {"vehicles.models.3": "multicopter"})
    assert [mixed.setpoint_mode(i) for i in (2, 3)] == ["velocity", "position_velocity"]


def test_point_models_under_velocity_setpoints_keep_the_first_order_lead() -> None:
    cfg = load_config(None, {"links.mavlink.delay_s": "0.03"})
    assert lead.command_lead(cfg, 1) == 0.15 + 0.03  # tau_v + delays, as before
    si = load_config(None, {"vehicles.model": "single_integrator"})
    assert lead.command_lead(si, 1) == 0.0
    off = load_config(None, {"vehicles.model": "multicopter", "vehicles.lag_compensation": "off"})
    assert lead.command_lead(off, 1) == 0.0
    for c in (cfg, si, off):  # a first-order lead cancels the lag's gain too; "off" is off
        assert lead.command_gain(c, 1) == 1.0


def test_matched_lead_of_a_first_order_lag_is_its_time_constant() -> None:
    assert lead.matched_lead(lambda s: 1 / (1 + 0.3 * s), 0.4) == pytest.approx(0.3, rel=1e-12)
    assert lead.matched_lead(lambda s: 1 + 0j, 0.4) == 0.0
    assert lead.matched_lead(lambda s: 1 / (1 + s), 0.0) == 0.0


def test_matched_gain_undoes_the_loop_and_the_lead() -> None:
    def g(s: complex) -> complex:  # a first-order lag with a gain of 1.2
        return 1.2 / (1 + 0.3 * s)

    tau = lead.matched_lead(g, 0.4)
    assert lead.matched_gain(g, 0.4, tau) == pytest.approx(1 / 1.2, rel=1e-12)
    assert lead.matched_gain(g, 0.0, tau) == 1.0


def test_position_gain_is_the_emulated_vehicles() -> None:
    assert vehicle.VehicleParams().kp_pos == lead.POSITION_GAIN
    cfg = load_config(None, {"vehicles.model": "multicopter", "vehicles.multicopter.kp_xy": "1.5"})
    assert lead.position_gain(cfg, 1) == 1.5 == vehicle_params(cfg, 1).multicopter.kp_xy


def steady_phase(params: multicopter.MulticopterParams, w: float) -> float:
    """The model's velocity lag [rad] behind a setpoint of 0.33 m/s turning at w [rad/s]."""
    dt, v_set = 0.005, 0.33
    p, v = (0.0, 0.0, 0.0), (v_set, 0.0, 0.0)
    loop, lags = multicopter.at_rest(v), []
    for k in range(int(60 / dt)):
        t = k * dt
        sp = (v_set * math.cos(w * t), v_set * math.sin(w * t), 0.0)
        p, v, loop = multicopter.advance(p, v, loop, sp, (0.0, 0.0, 0.0), dt, params)
        if t > 40:
            lags.append(cmath.phase(complex(*sp[:2]) / complex(*v[:2])))
    return sum(lags) / len(lags)


def test_multicopter_response_matches_the_model_it_stands_for() -> None:
    # The PI loop's phase at the formation's rate, against world.multicopter stepped at 200 Hz
    # without its shaping stage (which adds its own small lag): within 0.15 deg.
    cfg = load_config(None, {"vehicles.model": "multicopter"})
    w = lead.steady_rate(cfg)
    h = lead.velocity_loop(cfg, 1)
    unshaped = multicopter.MulticopterParams(acc_hor=math.inf, jerk=math.inf)
    assert -cmath.phase(h(1j * w)) == pytest.approx(
        steady_phase(unshaped, w), abs=math.radians(0.15)
    )


def test_feed_forward_shrinks_the_lag_the_lead_has_to_cancel() -> None:
    cfg = load_config(None, {"vehicles.model": "multicopter"})
    v_lead = lead.command_lead(with_mode(cfg, "velocity"), 1)
    pv_lead = lead.command_lead(cfg, 1)
    assert 0.45 < v_lead < 0.6  # PX4's PI loop lags ~10 deg at 0.33 rad/s
    assert 0.0 < pv_lead < 0.1 * v_lead
    g = lead.flown(cfg, 1)
    w = lead.steady_rate(cfg)
    assert abs(cmath.phase(g(1j * w))) < math.radians(1.0)


def test_position_setpoint_feeds_its_velocity_forward() -> None:
    params = vehicle.VehicleParams(model="second_order")
    state = vehicle.VehicleState((1.0, 2.0, 1.0))
    sp = vehicle.PositionSetpoint((1.0, 2.0, 1.0), (0.3, -0.2, 0.0))
    assert vehicle.command_velocity(state, sp, params) == pytest.approx((0.3, -0.2, 0.0))
    behind = vehicle.VehicleState((0.9, 2.0, 1.0))  # 0.1 m behind: the P loop adds 0.1 m/s
    assert vehicle.command_velocity(behind, sp, params) == pytest.approx((0.4, -0.2, 0.0))
    plain = vehicle.PositionSetpoint((1.0, 2.0, 1.0))
    assert vehicle.command_velocity(state, plain, params) == (0.0, 0.0, 0.0)


def test_single_integrator_tracks_a_moving_goal_without_lag_with_feed_forward() -> None:
    params = vehicle.VehicleParams(model="single_integrator")
    s_ff = s_p = vehicle.VehicleState((0.0, 0.0, 1.0))
    dt, v = 0.005, (0.5, 0.0, 0.0)
    for k in range(1, 401):
        goal = (0.5 * k * dt, 0.0, 1.0)
        s_ff = vehicle.step(s_ff, vehicle.PositionSetpoint(goal, v), dt, params)
        s_p = vehicle.step(s_p, vehicle.PositionSetpoint(goal), dt, params)
    assert s_ff.position[0] == pytest.approx(1.0 - 0.5 * dt, abs=0.01)  # within a step
    assert s_p.position[0] < 1.0 - 0.4  # the P loop alone lags v / kp = 0.5 m


def test_decode_position_with_velocity_feed_forward() -> None:
    msg = SimpleNamespace(
        coordinate_frame=1, type_mask=1472, x=1.0, y=2.0, z=-1.0, vx=0.1, vy=0.2, vz=0.0
    )
    sp = decode_setpoint(msg)
    assert sp == vehicle.PositionSetpoint((2.0, 1.0, 1.0), (0.2, 0.1, -0.0))
    assert decode_setpoint(SimpleNamespace(**{**vars(msg), "vx": math.nan})) is None


def flown_circle(cfg, mode: str) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """The emulated multicopter (world.vehicle at 200 Hz, shaping included) commanded as the
    agent commands it at ω*: u of speed D* ω* turning at ω*, led by atan(τ ω*) and scaled by
    the gain; under position_velocity integrated into the goal it is fed forward with.  Its
    mean speed over D* ω* and its velocity's phase against the unled u [rad], after 40 s."""
    cfg = with_mode(cfg, mode)
    w, params = lead.steady_rate(cfg), vehicle_params(cfg, 1)
    tau, gain = lead.command_lead(cfg, 1), lead.command_gain(cfg, 1)
    led = gain * complex(1.0, tau * w)
    dt, goal = 0.005, complex(1.0, 0.0)
    state = vehicle.VehicleState((1.0, 0.0, 1.0), (0.0, w, 0.0))
    speeds, phases = [], []
    for k in range(int(60 / dt)):
        u = 1j * w * complex(math.cos(w * k * dt), math.sin(w * k * dt)) * led
        if mode == "position_velocity":
            sp: vehicle.Setpoint = vehicle.PositionSetpoint((goal.real, goal.imag, 1.0),
                                                            (u.real, u.imag, 0.0))  # fmt: skip
            goal += u * dt
        else:
            sp = vehicle.VelocitySetpoint((u.real, u.imag, 0.0))
        state = vehicle.step(state, sp, dt, params)
        if k * dt > 40.0:
            v = complex(state.velocity[0], state.velocity[1])
            speeds.append(abs(v) / w)
            phases.append(cmath.phase(v / (u / led)))
    return sum(speeds) / len(speeds), sum(phases) / len(phases)


@pytest.mark.parametrize("mode", ["velocity", "position_velocity"])
def test_the_led_and_scaled_command_flies_the_integrator_at_the_formations_rate(mode) -> None:
    # (12) takes the neighbour to turn at the ω it published: the multicopter flies D* ω*
    # (within 0.5 %; the shaping stage, not in the model, and the 200 Hz steps make the rest)
    # along the tangent (within 0.3 deg) of the command the law gives for an integrator.
    cfg = load_config(None, {"vehicles.model": "multicopter"})
    speed, phase = flown_circle(cfg, mode)
    assert speed == pytest.approx(1.0, abs=0.005)
    assert abs(phase) < math.radians(0.3)
    off = load_config(None, {"vehicles.model": "multicopter", "vehicles.lag_compensation": "off"})
    speed_off, _ = flown_circle(off, "position_velocity")
    assert speed_off > 1.04  # uncompensated, the loop's gain makes it turn ~5 % faster
