"""The ring's membership in the agent core: the neighbour, the rule's constants and the rows
follow the live ring; rows of another ring are refused and counted."""

import math
from dataclasses import replace

import pytest

from agent.core.agent import AgentCore
from agent.core.geometry import bearing
from agent.core.graph import ring_constants
from agent.core.membership import Ring, full_ring
from agent.core.params import ControlParams
from agent.core.row import CloudRow
from agent.core.rule_a import RuleAConstants

TARGET = (0.0, 0.0)
P5 = ControlParams(n=5, kappa=1.0, alpha=0.5)
WITHOUT_3 = full_ring(5).without(3)  # version 1: (1, 2, 4, 5)


def on_circle(theta):
    return (math.cos(theta), math.sin(theta))


def running(i, p=P5, theta=0.0, ring=None):
    a = AgentCore(i, p) if ring is None else AgentCore(i, p, ring=ring)
    y = on_circle(theta)
    a.on_measurement(0.0, y, bearing(TARGET, y))
    return a, y


def row_of(j, t, theta, omega, tau_next, ring=0):
    return CloudRow(j, t, bearing(TARGET, on_circle(theta)), omega, tau_next, ring)


def test_default_is_the_full_ring_of_version_0():
    a, y = running(2)
    assert a.ring == full_ring(5) and a.j == 3 and a.on_ring
    assert a.initial_row(0.0, y).ring == 0


def test_neighbour_after_a_leave_and_an_access_at_once():
    a, y = running(2)
    a.on_access(0.0, y, row_of(3, 0.0, 1.3, 1.2, 0.0))
    assert a.tau_next > 0.5
    assert a.on_membership(0.5, WITHOUT_3) == 0.5  # RUNNING: access at once
    assert a.j == 4 and a.ring == WITHOUT_3 and a.counters.ring_changes == 1
    assert a.neighbour_row is None  # what was known of agent 3 is dropped


def test_a_ring_not_newer_is_ignored():
    a, _ = running(2, ring=WITHOUT_3)
    tau_next = a.tau_next
    assert a.on_membership(1.0, full_ring(5)) == tau_next
    assert a.on_membership(1.0, Ring(1, (1, 2, 3, 4, 5))) == tau_next
    assert a.ring == WITHOUT_3 and a.j == 4 and a.counters.ring_changes == 0


def test_an_unmeasured_agent_keeps_its_schedule():
    a = AgentCore(2, P5)
    assert a.on_membership(1.0, WITHOUT_3) == 0.0 and a.j == 4


def test_rule_a_constants_are_the_live_rings():
    p = replace(P5, rule="A")
    a, _ = running(4, p, ring=WITHOUT_3)
    k, rc = a.rule.k, ring_constants(4, 1.0)
    assert k == RuleAConstants.from_params(p, 4)
    assert k.a == rc.lam and k.delta == rc.delta and k.gamma == rc.gamma
    assert k.c == pytest.approx(rc.norm_bt * 2.0 * p.rule_a.sigma0)  # ‖B_T‖ √4 ς_0
    assert k != RuleAConstants.from_params(p)  # not the ring of 5's


def test_rule_c_spacing_is_the_live_rings():
    a, _ = running(4, replace(P5, rule="C"), ring=WITHOUT_3)
    assert a.rule.local_error(math.pi / 2 + 0.1) == pytest.approx(0.1)  # β* = 2π/4


@pytest.mark.parametrize("rule", ["A", "B", "C"])
def test_on_a_ring_of_4_of_5_an_agent_acts_as_its_place_on_a_fleet_of_4(rule):
    """Agent 4 follows 5 on (1, 2, 4, 5): place 3 following place 4 (γ_4 of the ring of 4)."""
    live, _ = running(4, replace(P5, rule=rule), theta=0.3, ring=WITHOUT_3)
    four, _ = running(3, replace(P5, n=4, rule=rule), theta=0.3)
    y = on_circle(0.3)
    for t, theta_j, omega_j in ((0.0, 2.1, 1.7), (0.9, 2.6, 1.9), (2.0, 4.0, 1.4)):
        got = live.on_access(t, y, row_of(5, t, theta_j, omega_j, t + 0.5, ring=1))
        want = four.on_access(t, y, row_of(4, t, theta_j, omega_j, t + 0.5))
        assert (got.beta_hat, got.omega, got.tau_next) == (want.beta_hat, want.omega, want.tau_next)
        assert got.upload.ring == 1 and got.upload.agent == 4
    assert live.counters.ring_mismatch == 0


def test_a_row_of_another_ring_is_refused_and_counted():
    a, y = running(2)
    a.on_membership(0.0, WITHOUT_3)
    out = a.on_access(0.0, y, row_of(4, 0.0, 2.0, 1.5, 0.0, ring=0))  # written under v0
    assert out.beta_hat is None and a.counters.ring_mismatch == 1
    assert out.tau_next == pytest.approx(P5.no_row_retry) and out.upload.ring == 1
    out = a.on_access(0.1, y, row_of(3, 0.1, 1.2, 1.5, 0.1, ring=1))  # the old neighbour's
    assert out.beta_hat is None and a.counters.ring_mismatch == 2
    out = a.on_access(0.2, y, row_of(4, 0.2, 2.0, 1.5, 0.3, ring=1))
    assert out.beta_hat == pytest.approx(2.0) and a.counters.ring_mismatch == 2


def test_off_the_ring_the_agent_holds_and_polls_then_rejoins():
    a, y = running(3)
    a.on_access(0.0, y, row_of(4, 0.0, 1.3, 1.7, 0.0))
    assert a.omega > 0.0
    assert a.on_membership(1.0, WITHOUT_3) == 1.0 and not a.on_ring
    assert a.j == 4  # the one it would follow if let in
    out = a.on_access(1.0, y, row_of(4, 1.0, 1.3, 1.7, 1.0, ring=1))
    assert out.omega == 0.0 and out.held and out.beta_hat is None
    assert out.tau_next == pytest.approx(1.0 + P5.hold_poll) and out.upload.ring == 1
    assert a.velocity(y) == (0.0, 0.0) and a.counters.off_ring == 1
    back = WITHOUT_3.with_member(3)  # version 2
    assert a.on_membership(1.1, back) == 1.1 and a.on_ring and a.j == 4
    out = a.on_access(1.1, y, row_of(4, 1.1, 1.3, 1.7, 1.5, ring=2))
    assert out.beta_hat == pytest.approx(1.3) and out.omega == pytest.approx(1.8)
    assert out.upload.ring == 2 and a.counters.off_ring == 1


def test_alone_on_the_ring_the_agent_circles_at_kappa_alpha():
    a, y = running(2, ring=Ring(4, (2,)))
    out = a.on_access(0.0, y, row_of(2, 0.0, 0.0, 1.0, 0.0, ring=4))
    assert out.omega == pytest.approx(P5.kappa * P5.alpha) and not out.held
    assert out.tau_next == pytest.approx(P5.hold_poll)


def test_a_ring_with_an_unknown_agent_is_refused():
    with pytest.raises(ValueError, match=r"ring\.members"):
        AgentCore(1, P5, ring=Ring(1, (1, 6)))
