"""The safety layer outside the paper: hold behind a close neighbour, stop behind a gone one."""

import math

import pytest

from agent.core.agent import AgentCore
from agent.core.geometry import bearing, rot
from agent.core.params import ControlParams
from agent.core.row import CloudRow

TARGET = (0.0, 0.0)
KAPPA, ALPHA, BETA_MIN = 1.0, 0.5, 0.2


def on_circle(theta):
    return (math.cos(theta), math.sin(theta))


def agent(min_separation=BETA_MIN, **kw):
    a = AgentCore(
        1, ControlParams(n=5, kappa=KAPPA, alpha=ALPHA, min_separation=min_separation, **kw)
    )
    y = on_circle(0.0)
    a.on_measurement(0.0, y, bearing(TARGET, y))
    return a, y


def row(t, theta, omega, tau_next):
    return CloudRow(2, t, bearing(TARGET, on_circle(theta)), omega, tau_next)


def test_off_by_default_the_paper_law_is_untouched():
    a, y = agent(min_separation=0.0)
    out = a.on_access(0.0, y, row(0.0, 0.1, 0.0, 0.0))  # 0.1 rad behind a standing vehicle
    assert out.omega == pytest.approx(KAPPA * (ALPHA + 0.1))
    assert out.tau_next == pytest.approx(0.1 / out.omega)  # (28) as printed
    assert not out.held


def test_closer_than_beta_min_holds_and_polls():
    a, y = agent()
    out = a.on_access(0.0, y, row(0.0, 0.15, 1.0, 1.0))
    assert out.held and out.omega == 0.0 and out.upload.omega == 0.0
    assert a.velocity(y) == (0.0, 0.0)  # (8b) with omega = 0: the vehicle hovers
    assert out.tau_next == pytest.approx(a.params.hold_poll)
    assert a.counters.separation_holds == 1


def test_a_running_neighbour_does_not_shorten_rule_b():
    # omega_j >= kappa*alpha: it runs (8a) and moves away at least that fast
    a, y = agent()
    out = a.on_access(0.0, y, row(0.0, 1.2, KAPPA * ALPHA, 2.0))
    assert out.tau_next == pytest.approx(1.2 / (KAPPA * (ALPHA + 1.2)))


def test_a_standing_neighbour_is_approached_no_closer_than_beta_min():
    a, y = agent()
    out = a.on_access(0.0, y, row(0.0, 1.0, 0.0, 0.0))
    # Rule B would come back after sweeping the whole gap; the guard before closing to beta_min
    assert out.tau_next == pytest.approx((1.0 - BETA_MIN) / out.omega)
    # flying at omega until then leaves exactly beta_min
    swept = out.omega * (out.tau_next - 0.0)
    assert 1.0 - swept == pytest.approx(BETA_MIN)


def test_a_gone_neighbour_is_taken_as_held_where_its_radio_stops_it():
    a, y = agent(neighbour_hold_delay=0.3)
    first = a.on_access(0.0, y, row(0.0, 1.2, 1.7, 0.7))
    assert first.tau_next > 0.5
    t_left = 0.4
    assert a.on_neighbour(t_left, alive=False) == t_left  # re-plan now
    # the cloud serves its last row (written at 0.1 s, after the one this agent saw): its
    # vehicle flew on until 0.1 + 0.3 s and stands there
    y_now = rot(y, first.omega * t_left)
    last = CloudRow(2, 0.1, rot(bearing(TARGET, on_circle(1.2)), 1.7 * 0.1), 1.8, 0.8)
    out = a.on_access(t_left, y_now, last)
    gap = 1.2 + 1.7 * 0.1 + 1.8 * 0.3 - first.omega * t_left
    assert out.beta_hat == pytest.approx(gap, abs=1e-9)
    assert out.tau_next == pytest.approx(t_left + (gap - BETA_MIN) / out.omega)
    assert a.neighbour_row == last  # the real row is kept; the held view is computed from it
    # it comes back: a row written after it left replaces the held view
    a.on_neighbour(0.6, alive=True)
    back = a.on_access(out.tau_next, y_now, row(out.tau_next, 2.0, 1.5, out.tau_next + 0.5))
    assert a.neighbour_row.omega == 1.5 and not a.neighbour_gone and not back.held


def test_a_row_written_after_leaving_proves_the_neighbour_is_back():
    a, y = agent()
    a.on_access(0.0, y, row(0.0, 1.2, 1.7, 0.7))
    a.on_neighbour(0.2, alive=False)
    out = a.on_access(0.5, y, row(0.45, 1.2, 1.7, 1.0))  # before its "joined" arrived
    assert not a.neighbour_gone
    assert out.omega == pytest.approx(KAPPA * (ALPHA + out.beta_hat))


def test_neighbour_events_without_the_guard_change_nothing():
    a, y = agent(min_separation=0.0)
    a.on_access(0.0, y, row(0.0, 1.2, 1.7, 0.7))
    before = (a.neighbour_row, a.tau_next)
    assert a.on_neighbour(0.4, alive=False) == before[1]
    assert (a.neighbour_row, a.tau_next) == before
    out = a.on_access(before[1], rot(y, a.omega * before[1]), row(0.0, 1.2, 1.7, 0.7))
    assert out.omega > KAPPA * ALPHA  # extrapolated as the paper does: no held view


@pytest.mark.parametrize("bad", [-0.1, 2 * math.pi / 5])
def test_min_separation_out_of_range_is_named(bad):
    with pytest.raises(ValueError, match="min_separation"):
        ControlParams(n=5, min_separation=bad)


def test_a_vehicle_that_does_not_follow_is_reported_standing_still():
    a, y = agent(min_separation=0.0)  # independent of the guard
    first = a.on_access(0.0, y, row(0.0, 1.2, 1.7, 0.7))
    assert a.on_vehicle(0.3, following=False) == 0.3  # upload the truth now
    out = a.on_access(0.3, y, row(0.0, 1.2, 1.7, 0.7))
    assert out.held and out.omega == 0.0 and out.upload.omega == 0.0
    assert out.tau_next == pytest.approx(0.3 + a.params.hold_poll)
    assert a.on_vehicle(0.5, following=False) == out.tau_next  # no change, no re-plan
    assert a.on_vehicle(0.6, following=True) <= 0.6  # resume at once (the poll was due)
    back = a.on_access(0.6, y, row(0.5, 1.2, 1.7, 1.0))
    assert not back.held and back.omega == pytest.approx(KAPPA * (ALPHA + back.beta_hat))
    assert first.omega > 0.0
