"""The launcher's observer: mission metrics from poses and events."""

import math

import pytest

from deploy.base import wire
from deploy.launch.observer import Observer


def ring_poses(obs, t, angles, r=1.0):
    for i, a in enumerate(angles, start=1):
        obs.on_pose(wire.Pose(i, t, r * math.cos(a), r * math.sin(a), 1.0, int(t * 100)))


def test_convergence_times_are_settling_times():
    obs = Observer(n=4, target=(0.0, 0.0), d_star=1.0, sample_period=0.1)
    for k in range(100):
        t = k * 0.1
        spread = 0.5 * math.exp(-t)  # angles settle to π/2
        r = 1.0 + 0.3 * math.exp(-2 * t)
        ring_poses(obs, t, [0, math.pi / 2 + spread, math.pi, 3 * math.pi / 2 - spread], r)
    c = obs.convergence(tol=0.01)
    # β = π/2 ± 0.5e^{-t}: within 1 % of π/2 once t ≥ ln(0.5/(0.01·π/2)) = 3.46 s (on the
    # 0.1 s grid); distance 0.3e^{-2t} ≤ 0.01 once t ≥ ln(30)/2 = 1.70 s
    assert c["t_angles_s"] == pytest.approx(math.log(0.5 / (0.01 * math.pi / 2)), abs=0.15)
    assert c["t_distance_s"] == pytest.approx(0.5 * math.log(30), abs=0.15)
    fe = obs.final_errors()
    assert max(abs(d) for d in fe["distance_m"]) < 1e-6


def test_access_rates_and_events():
    obs = Observer(n=2, target=(0.0, 0.0), d_star=1.0)
    for k in range(10):
        obs.on_event(wire.AgentEvent(1, 0.5 * k, "access", ""))
    obs.on_event(wire.AgentEvent(2, 1.0, "timeout", "cloud download"))
    rates = obs.access_rates(0.0, 5.0)
    assert rates == {1: pytest.approx(2.0), 2: 0.0}
    assert obs.timeouts == {2: 1}
    assert obs.events[0][2] == "timeout"


def test_no_snapshot_until_every_agent_has_a_pose():
    obs = Observer(n=3, target=(0.0, 0.0), d_star=1.0)
    ring_poses(obs, 0.0, [0.0, 1.0])
    assert obs.snapshot(0.0) is None
    assert obs.series() == []


def test_a_replayed_pose_cannot_freeze_an_agents_track():
    obs = Observer(n=1, target=(0.0, 0.0), d_star=1.0, sample_period=0.1)
    obs.on_pose(wire.Pose(1, 0.0, 1.0, 0.0, 1.0, 10))
    obs.on_pose(wire.Pose(1, 1e300, 5.0, 5.0, 1.0, 3))  # old seq, absurd time: a replay
    obs.on_pose(wire.Pose(1, 0.2, 0.0, 1.0, 1.0, 30))
    assert [p[0] for p in obs.poses[1]] == [0.0, 0.2]


def test_an_agent_passing_its_neighbour_is_reported_with_the_vehicles_it_brought_together():
    # N = 4: agent 1 runs ahead past agent 2 (the winding goes 1 -> 2), then the wound ring
    # settles at β = π, where agents 1 and 3 share a point: "converged", yet a collision
    obs = Observer(n=4, target=(0.0, 0.0), d_star=1.0, sample_period=0.1)
    for k in range(60):
        t = k * 0.1
        a1 = min(0.3 * t, 1.2 + 0.01 * k)  # 0 -> past agent 2 at 1.0
        ring_poses(obs, t, [a1, 1.0, 2.5, 4.0])
    for k in range(60, 120):
        t = k * 0.1
        ring_poses(obs, t, [math.pi, 0.0, math.pi, 0.0])
    ring = obs.ring_order()
    assert (ring["winding_initial"], ring["winding_final"]) == (1, 2)
    assert ring["closest_pair"] == [1, 3] and ring["closest_m"] == pytest.approx(0.0, abs=1e-9)
    assert ring["closest_final_m"] == pytest.approx(0.0, abs=1e-9)
    assert obs.final_errors()["angle_rad"] == pytest.approx([0.0] * 4, abs=1e-9)


def test_a_ring_that_keeps_its_order_reports_its_spacing():
    obs = Observer(n=4, target=(0.0, 0.0), d_star=1.0, sample_period=0.1)
    for k in range(20):
        ring_poses(obs, k * 0.1, [0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi])
    ring = obs.ring_order()
    assert ring["winding_initial"] == ring["winding_final"] == 1
    assert ring["closest_m"] == pytest.approx(math.sqrt(2), abs=1e-9)
    assert Observer(n=4, target=(0.0, 0.0), d_star=1.0).ring_order()["winding_final"] is None


def test_the_formation_is_judged_against_the_live_ring():
    """Five vehicles on a regular pentagon until agent 3 leaves the ring at t = 5 s; from then
    the four others stand on a square while vehicle 3 stays where it was: the error is measured
    against 2π/4 among the members, and the ring's history is reported."""
    obs = Observer(n=5, target=(0.0, 0.0), d_star=1.0, sample_period=0.1)
    pentagon = [2 * math.pi * k / 5 for k in range(5)]
    square = [0.0, math.pi / 2, pentagon[2], math.pi, 3 * math.pi / 2]
    for k in range(100):
        t = k * 0.1
        if t >= 5.0:
            obs.on_ring(t, wire.RingState(1, (1, 2, 4, 5)))
        ring_poses(obs, t, pentagon if t < 5.0 else square)
    obs.on_ring(9.9, wire.RingState(1, (1, 2, 3, 4, 5)))  # the same version again: ignored
    assert obs.ring_at(4.9).n == 5 and obs.ring_at(5.0).members == (1, 2, 4, 5)
    assert obs.ring_history() == [
        {"version": 0, "members": [1, 2, 3, 4, 5], "t": None},
        {"version": 1, "members": [1, 2, 4, 5], "t": 5.0},
    ]
    fe = obs.final_errors()
    assert len(fe["angle_rad"]) == 4 and max(abs(e) for e in fe["angle_rad"]) < 1e-9
    assert obs.convergence()["t_angles_s"] == 0.0  # formed on either ring, never off it
    assert obs.common_time() == pytest.approx(9.9)
    order = obs.ring_order()
    assert 3 not in order["closest_pair"] and order["closest_final_m"] == pytest.approx(
        math.sqrt(2)
    )
