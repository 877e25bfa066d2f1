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


def agent(min_separation=BETA_MIN, guard_lead=0.0, **kw):
    a = AgentCore(
        1,
        ControlParams(
            n=5,
            kappa=KAPPA,
            alpha=ALPHA,
            min_separation=min_separation,
            guard_lead=guard_lead,
            **kw,
        ),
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


def test_a_neighbour_running_past_our_interval_does_not_shorten_rule_b():
    # it keeps omega_j = kappa*alpha until its access at 2 s, after Rule B's 0.71 s
    a, y = agent()
    out = a.on_access(0.0, y, row(0.0, 1.2, KAPPA * ALPHA, 2.0))
    assert out.tau_next == pytest.approx(1.2 / (KAPPA * (ALPHA + 1.2)))


def test_a_neighbour_that_may_stop_at_its_next_access_shortens_the_interval():
    # it keeps omega_j = 1.7 until 0.1 s, then may stand still (its own guard, or held): the
    # gap shrinks by (omega - 1.7) * 0.1, then at omega, and must not fall below beta_min
    a, y = agent()
    out = a.on_access(0.0, y, row(0.0, 1.2, 1.7, 0.1))
    omega = KAPPA * (ALPHA + 1.2)
    assert out.omega == pytest.approx(omega)
    room_left = 1.2 - BETA_MIN - (omega - 1.7) * 0.1
    assert out.tau_next == pytest.approx(0.1 + room_left / omega)
    assert out.tau_next < 1.2 / omega  # earlier than Rule B's own interval


def test_within_two_leads_of_beta_min_it_holds_instead_of_accessing_every_millisecond():
    a, y = agent(guard_lead=0.05)
    omega = KAPPA * (ALPHA + 0.25)
    # behind a standing neighbour 0.25 rad ahead: it would reach beta_min in 0.067 s < 0.1 s
    out = a.on_access(0.0, y, row(0.0, 0.25, 0.0, 0.0))
    assert (0.25 - BETA_MIN) / omega < 0.1
    assert out.held and out.omega == 0.0 and out.tau_next == pytest.approx(a.params.hold_poll)
    # 0.3 rad ahead: 0.133 s of room, so one access 0.05 s early
    out = a.on_access(0.2, y, row(0.2, 0.3, 0.0, 0.0))
    omega = KAPPA * (ALPHA + 0.3)
    assert not out.held
    assert out.tau_next == pytest.approx(0.2 + (0.3 - BETA_MIN) / omega - 0.05)


def test_the_guard_plans_guard_lead_early():
    a, y = agent(guard_lead=0.05)
    out = a.on_access(0.0, y, row(0.0, 1.0, 0.0, 0.0))
    assert out.tau_next == pytest.approx((1.0 - BETA_MIN) / out.omega - 0.05)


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
    # process went at about t_left, its radio held its vehicle 0.3 s later, and it stands there
    y_now = rot(y, first.omega * t_left)
    last = CloudRow(2, 0.1, rot(bearing(TARGET, on_circle(1.2)), 1.7 * 0.1), 1.8, 0.8)
    out = a.on_access(t_left, y_now, last)
    gap = 1.2 + 1.7 * 0.1 + 1.8 * (t_left + 0.3 - 0.1) - first.omega * t_left
    assert out.beta_hat == pytest.approx(gap, abs=1e-9)
    assert out.tau_next == pytest.approx(t_left + (gap - BETA_MIN) / out.omega)
    assert a.neighbour_row == last  # the real row is kept; the held view is computed from it
    # it comes back: a row written after it left replaces the held view
    a.on_neighbour(0.6, alive=True)
    back = a.on_access(out.tau_next, y_now, row(out.tau_next, 2.0, 1.5, out.tau_next + 0.5))
    assert a.neighbour_row.omega == 1.5 and not a.neighbour_gone and not back.held


def test_a_neighbour_held_by_its_radio_stands_where_its_row_puts_it_then():
    a, y = agent()
    first = a.on_access(0.0, y, row(0.0, 1.2, 1.7, 0.7))
    # its radio reports at 0.9 s that it held the vehicle from 0.55 s (the commands went stale)
    a.on_neighbour(0.9, alive=False, stopped_at=0.55)
    y_now = rot(y, first.omega * 0.9)
    out = a.on_access(0.9, y_now, row(0.0, 1.2, 1.7, 0.7))
    assert out.beta_hat == pytest.approx(1.2 + 1.7 * 0.55 - first.omega * 0.9, abs=1e-9)
    a.on_neighbour(1.0, alive=True)  # commanded again: the view holds until it writes a row
    assert a.neighbour_gone
    a.on_access(1.1, y_now, row(1.05, 2.0, 1.5, 1.6))
    assert not a.neighbour_gone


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


def _blind_pass(min_separation):
    """Agent 1 plans behind a neighbour 0.5 rad ahead that announces ω_j = 0.5 until 0.5 s;
    the neighbour then stands (its own guard) while agent 1's accesses are lost and it flies
    on at ω = 1 for 1 s, past the neighbour by 0.25 rad."""
    a, y = agent(min_separation=min_separation)
    first = a.on_access(0.0, y, row(0.0, 0.5, 0.5, 0.5))
    assert first.omega == pytest.approx(KAPPA * (ALPHA + 0.5))
    a.on_access_timeout(first.tau_next + 0.25)  # the access the guard planned got no answer
    y = on_circle(1.0)
    return a, a.on_access(1.0, y, row(0.5, 0.75, 0.0, 1.1)), y


def test_an_agent_that_flew_past_its_neighbour_unseen_holds_until_it_has_passed_again():
    a, out, y = _blind_pass(BETA_MIN)
    # (12) reads 2π − 0.25; from the last access the gap was known to be about 0 (and at
    # least -0.25): the agent is 0.25 rad past its neighbour, and holds
    assert out.overtaken and out.beta_hat == pytest.approx(-0.25)
    assert out.held and out.omega == 0.0 and out.upload.omega == 0.0
    assert a.counters.overtaken == 1
    # the neighbour moves on and passes it: the gap is positive again, still held below β_min
    out = a.on_access(1.3, y, row(1.3, 1.1, 0.5, 1.5))
    assert not out.overtaken and out.beta_hat == pytest.approx(0.1) and out.held
    # and once it is β_min ahead, the agent follows it again, in the ring's order
    out = a.on_access(2.0, y, row(2.0, 1.5, 0.5, 2.5))
    assert not out.held and out.beta_hat == pytest.approx(0.5)
    assert out.omega == pytest.approx(KAPPA * (ALPHA + 0.5))


def test_without_the_guard_the_overtaking_agent_speeds_on_and_the_ring_winds_up():
    _, out, _ = _blind_pass(0.0)
    assert not out.overtaken and out.beta_hat == pytest.approx(2 * math.pi - 0.25)
    assert out.omega == pytest.approx(KAPPA * (ALPHA + 2 * math.pi - 0.25))  # (8a) as printed


def test_a_gap_that_grew_as_announced_is_not_taken_for_an_overtaking():
    # the neighbour announced ω_j = 6 until 2 s: a gap of 5.5 rad after 1 s is what it said
    a, y = agent()
    a.on_access(0.0, y, row(0.0, 1.0, 6.0, 2.0))
    y = on_circle(1.5)
    out = a.on_access(1.0, y, row(1.0, 7.0, 6.0, 2.0))
    assert not out.overtaken and out.beta_hat == pytest.approx(5.5)
    assert out.omega == pytest.approx(KAPPA * (ALPHA + 5.5))


def test_a_reading_more_than_one_slot_past_is_taken_as_read():
    # the agent could have reached its neighbour, but 2π − 1.5 is more than 2π/N = 1.26 past:
    # an overtaking that far is not assumed
    a, y = agent()
    first = a.on_access(0.0, y, row(0.0, 0.5, 0.0, 0.0))  # behind a standing neighbour
    assert first.omega == pytest.approx(1.0)
    y = on_circle(2.0)  # its accesses lost, it flew on at 1 rad/s for 2 s
    out = a.on_access(2.0, y, row(2.0, 0.5, 0.0, 2.0))
    assert not out.overtaken and out.beta_hat == pytest.approx(2 * math.pi - 1.5)


def test_an_agent_past_a_neighbour_that_never_comes_waits_only_a_bounded_time():
    # a running neighbour flies at >= κα and passes within (2π/N + β_min)/(κα) = 2.9 s; one
    # that does not (it stands for good, or it was no overtaking) cannot hold the agent for ever
    a, out, y = _blind_pass(BETA_MIN)
    assert out.overtaken
    patience = (2 * math.pi / 5 + BETA_MIN) / (KAPPA * ALPHA)
    out = a.on_access(1.0 + patience - 0.1, y, row(1.0, 0.75, 0.0, 1.0))
    assert out.overtaken and out.held
    out = a.on_access(1.0 + patience + 0.1, y, row(1.0, 0.75, 0.0, 1.0))
    assert not out.overtaken and out.beta_hat == pytest.approx(2 * math.pi - 0.25)
    assert not out.held


def test_the_own_travel_is_the_poses_not_the_commanded_speed():
    # cut off for 6 s, its vehicle held by the radio where it was: the agent's poses did not
    # move, so a large gap on its return is what it reads (the others closed up behind it),
    # not an overtaking, although ω_i (t - τ) says it flew 6 rad
    a, y = agent()
    first = a.on_access(0.0, y, row(0.0, 1.2, 1.0, 0.7))
    assert first.omega == pytest.approx(1.7)
    out = a.on_access(6.0, y, row(6.0, 5.5, 1.0, 6.7))  # its neighbour came round behind it
    assert not out.overtaken and out.beta_hat == pytest.approx(5.5)


def test_an_access_without_a_row_does_not_move_the_prediction_base():
    # behind a standing neighbour 0.5 rad ahead, agent 1 flies at ω = 1; its guard's access is
    # answered "no row yet" at 0.5 s (a cloud that lost its rows), and at 0.7 s it is 0.2 rad
    # past.  The gap is predicted from the last access that HAD a row (0.5 − 0.7 = −0.2 < β_min,
    # an overtaking).  Predicted from the row-less access instead (the β̂ of 0 s, and only the
    # 0.2 rad flown since 0.5 s), it would read 0.3 ≥ β_min, and 2π − 0.2 would wind the ring.
    a, y = agent()
    first = a.on_access(0.0, y, row(0.0, 0.5, 0.0, 0.0))
    assert first.omega == pytest.approx(1.0)
    a.on_access(0.5, on_circle(0.5), None)
    out = a.on_access(0.7, on_circle(0.7), row(0.7, 0.5, 0.0, 0.7))
    assert out.overtaken and out.beta_hat == pytest.approx(-0.2)
    assert out.held and out.omega == 0.0
