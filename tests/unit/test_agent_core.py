"""The agent core as a state machine: inputs with their time, outputs to act on."""

import math

import pytest

from agent.core.agent import AgentCore, CoreError, Phase
from agent.core.geometry import bearing
from agent.core.params import ControlParams
from agent.core.row import CloudRow

TARGET = (0.0, 0.0)


def on_circle(theta, r=1.0):
    return (r * math.cos(theta), r * math.sin(theta))


def running_agent(i=1, theta=0.0, **kw):
    p = ControlParams(n=5, kappa=1.0, alpha=0.5, **kw)
    a = AgentCore(i, p)
    y = on_circle(theta)
    a.on_measurement(0.0, y, bearing(TARGET, y))
    return a, y


def row_of(j, t, theta, omega, tau_next):
    y = on_circle(theta)
    return CloudRow(j, t, bearing(TARGET, y), omega, tau_next)


def test_no_velocity_or_access_before_the_first_measurement():
    a = AgentCore(1, ControlParams())
    assert a.phase is Phase.UNMEASURED
    with pytest.raises(CoreError, match="no bearing"):
        a.on_access(0.0, (1.0, 0.0), None)
    with pytest.raises(CoreError):
        a.velocity((1.0, 0.0))


def test_time_never_goes_backwards():
    a, y = running_agent()
    a.on_access(1.0, y, row_of(2, 1.0, 1.0, 1.5, 2.0))
    with pytest.raises(CoreError, match="backwards"):
        a.on_access(0.5, y, None)


def test_access_uses_eq12_and_eq8a_and_rule_b_eq28():
    a, y = running_agent(theta=0.0)
    out = a.on_access(0.0, y, row_of(2, 0.0, 1.2, 1.7, 0.0))
    assert out.beta_hat == pytest.approx(1.2, abs=1e-15)
    assert out.omega == pytest.approx(1.0 * (0.5 + 1.2))
    assert out.tau_next == pytest.approx(1.2 / 1.7)  # (28): sweep β̂ at ω
    assert out.upload == CloudRow(1, 0.0, a.phi_hat(y), out.omega, out.tau_next)


def test_no_row_yet_keeps_speed_and_retries():
    a, y = running_agent()
    w0 = a.omega
    out = a.on_access(0.0, y, None)
    assert out.beta_hat is None and out.omega == w0
    assert out.tau_next == pytest.approx(a.params.no_row_retry)
    assert a.counters.no_row == 1
    assert out.upload.agent == 1  # the agent still leaves its row for its predecessor


def test_an_older_row_than_one_already_seen_is_ignored():
    a, y = running_agent()
    new = row_of(2, 1.0, 1.5, 1.6, 1.8)
    a.on_access(1.0, y, new)
    out = a.on_access(1.2, y, row_of(2, 0.5, 1.0, 1.0, 1.0))  # reordered / stale reply
    assert out.stale_row and a.counters.stale_rows == 1
    assert a.neighbour_row == new


def test_a_row_not_the_neighbours_is_refused_as_no_row():
    a, y = running_agent(i=2)
    out = a.on_access(0.0, y, row_of(5, 0.0, 1.0, 1.0, 0.0))
    assert out.beta_hat is None and a.counters.ring_mismatch == 1 and a.counters.no_row == 1
    assert out.tau_next == pytest.approx(a.params.no_row_retry)


def test_timeout_retry_backs_off_and_keeps_speed():
    a, y = running_agent(retry_backoff=(0.1, 0.2, 0.4))
    a.on_access(0.0, y, row_of(2, 0.0, 1.0, 1.5, 0.0))
    w = a.omega
    times = [a.on_access_timeout(t) - t for t in (1.0, 2.0, 3.0, 4.0)]
    assert times == pytest.approx([0.1, 0.2, 0.4, 0.4])
    assert a.omega == w and a.counters.timeouts == 4
    a.on_access(5.0, y, row_of(2, 5.0, 1.0, 1.5, 5.5))
    assert a.on_access_timeout(6.0) == pytest.approx(6.1)  # success reset the back-off


def test_timeout_skip_waits_one_interval():
    a, y = running_agent(timeout_policy="skip")
    out = a.on_access(0.0, y, row_of(2, 0.0, 1.0, 1.5, 0.0))
    assert a.on_access_timeout(out.tau_next) == pytest.approx(2 * out.tau_next)


def test_rule_b_with_beta_hat_zero_binds_the_minimum_dwell():
    a, y = running_agent(min_dwell=0.01)
    out = a.on_access(0.0, y, row_of(2, 0.0, 0.0, 0.5, 0.0))  # neighbour on top of agent i
    assert out.beta_hat == 0.0 and out.dwell_bound
    assert out.tau_next == pytest.approx(0.01)
    assert a.counters.dwell_binds == 1


def test_zero_dwell_with_a_zero_interval_is_an_error_not_a_zeno_loop():
    a, y = running_agent(min_dwell=0.0)
    with pytest.raises(CoreError, match="zero access interval"):
        a.on_access(0.0, y, row_of(2, 0.0, 0.0, 0.5, 0.0))


def test_measurement_trigger_eq13_on_poses_matches_the_prediction():
    a, y = running_agent(theta=0.3)
    a.on_access(0.0, y, row_of(2, 0.0, 1.5, 2.0, 0.0))
    t_pred = a.next_measurement_time()
    w = a.omega
    assert t_pred == pytest.approx((math.pi / 2) / w)
    before = on_circle(0.3 + w * (t_pred - 1e-6))
    after = on_circle(0.3 + w * (t_pred + 1e-6))
    assert not a.measurement_due(before)
    assert a.measurement_due(after)
    # a vehicle pushed slightly backwards is not "2π - ε" ahead
    assert not a.measurement_due(on_circle(0.3 - 0.01))


def test_measurement_interval_lower_bound_of_theorem_1():
    # ω ≤ κ(α + 2π): the interval is at least (π/2)/(κ(α + 2π))
    a, y = running_agent(theta=0.0)
    a.on_access(0.0, y, row_of(2, 0.0, 2 * math.pi - 1e-9, 1.0, 0.0))
    assert a.next_measurement_time() >= (math.pi / 2) / (1.0 * (0.5 + 2 * math.pi)) - 1e-12


def test_initial_row_says_may_change_from_now():
    a, y = running_agent()
    r = a.initial_row(0.0, y)
    assert (r.tau, r.tau_next, r.omega) == (0.0, 0.0, pytest.approx(0.5))


def test_held_velocity_moves_along_the_arc_exactly():
    # a command held for T moves a single integrator to where (4)-(8b) would: on the circle
    a, y = running_agent(theta=0.0)
    a.on_access(0.0, y, row_of(2, 0.0, 1.2, 1.7, 0.0))
    T = 0.02
    u = a.velocity(y, hold=T)
    y1 = (y[0] + u[0] * T, y[1] + u[1] * T)
    assert math.hypot(*y1) == pytest.approx(1.0, abs=1e-12)
    assert math.atan2(y1[1], y1[0]) == pytest.approx(a.omega * T, abs=1e-12)
    # and tends to (8b) as the hold vanishes
    assert a.velocity(y, hold=1e-7) == pytest.approx(a.velocity(y), abs=1e-6)


def test_lead_compensates_a_first_order_velocity_lag():
    # a vehicle whose velocity follows the command through v' = (u - v)/τ: with the lead the
    # steady-state velocity on the orbit equals (8b)'s
    a, y = running_agent(theta=0.0)
    a.on_access(0.0, y, row_of(2, 0.0, 1.2, 1.7, 0.0))
    tau, w = 0.15, a.omega
    u_cmd = a.velocity(y, lead=tau)
    u_ideal = a.velocity(y)
    # steady state of the lag for a command rotating at ω: v = u_cmd / (1 + iωτ)
    c = complex(*u_cmd) / complex(1.0, w * tau)
    assert (c.real, c.imag) == pytest.approx(u_ideal, abs=1e-12)


def test_dead_reckoning_follows_the_commands_sent_since_the_pose():
    from agent.core.estimates import predict_position

    y, t_y = (1.0, 0.0), 10.0
    cmds = [(9.99, (0.0, 1.0)), (10.1, (-1.0, 0.0)), (10.2, (0.0, -2.0))]
    # 0.1 s at (0, 1), 0.1 s at (-1, 0), 0.05 s at (0, -2)
    assert predict_position(y, t_y, cmds, 10.25) == pytest.approx((0.9, 0.0))
    assert predict_position(y, t_y, cmds, 9.0) == y  # no prediction backwards
    assert predict_position(y, t_y, [], 11.0) == y
    # capped at max_age: a stale stream is not extrapolated further
    assert predict_position(y, t_y, cmds[:1], 12.0, max_age=0.5) == pytest.approx((1.0, 0.5))


def test_back_reckoning_undoes_the_commands_flown_since_t():
    from agent.core.estimates import back_reckon, predict_position

    cmds = [(9.99, (0.0, 1.0)), (10.1, (-1.0, 0.0)), (10.2, (0.0, -2.0))]
    # flown from 10.05 to 10.25: 0.05 s at (0, 1), 0.1 s at (-1, 0), 0.05 s at (0, -2)
    y_b = (0.9, 0.0)
    assert back_reckon(y_b, 10.25, cmds, 10.05) == pytest.approx((1.0, 0.05))
    # the inverse of reckoning forward from a pose at 10.0
    y_a = back_reckon(y_b, 10.25, cmds, 10.0)
    assert predict_position(y_a, 10.0, cmds, 10.25) == pytest.approx(y_b)
    assert back_reckon(y_b, 10.25, cmds, 10.25) == y_b
    assert back_reckon(y_b, 10.25, [], 10.0) == y_b
    # capped at max_age: only the last 0.1 s undone (0.05 s at (-1, 0), 0.05 s at (0, -2))
    assert back_reckon(y_b, 10.25, cmds, 9.0, max_age=0.1) == pytest.approx((0.95, 0.1))


def test_dead_reckoning_along_the_arc_beats_the_straight_line():
    # commands of a vehicle on the unit circle at 1.8 rad/s, one every 10 ms, through a 0.4 s gap
    from agent.core.estimates import predict_position

    w, dt = 1.8, 0.01
    cmds = [(k * dt, (-w * math.sin(w * k * dt), w * math.cos(w * k * dt))) for k in range(40)]
    end = predict_position((1.0, 0.0), 0.0, cmds, 0.4)
    line = predict_position((1.0, 0.0), 0.0, cmds[:1], 0.4)
    truth = (math.cos(w * 0.4), math.sin(w * 0.4))
    err_arc, err_line = math.dist(end, truth), math.dist(line, truth)
    assert err_arc < 0.02 < 0.2 < err_line  # ~1 cm (Euler at 10 ms) against ~0.25 m
