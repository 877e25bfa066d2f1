"""What the simulator reports: t_c against the winding the ring ends in, the measured steady
rate of Section VII-B, the start-up conventions on both engines, the waves of Rule A, how
often the minimum dwell binds, and the figures' trace of β_i(t)."""

import math
from collections import Counter
from dataclasses import replace

import numpy as np
import pytest

from agent.core.params import ControlParams
from world.sim.compare import dwell_binds, params_for
from world.sim.experiment import Batch, circle_log, circle_trace, initial_angles, run_batch
from world.sim.paper import PaperSettings, run_planar
from world.sim.reference import simulate
from world.sim.scenario import Scenario

VII_B = ControlParams(n=5, d_star=1.0, kappa=0.2, alpha=0.4, rule="B")


def box_start(seed: int) -> tuple[tuple[float, float], ...]:
    """Five starts uniform in a 4 m box around the target, numbered as drawn."""
    return tuple(
        (float(x), float(y)) for x, y in np.random.default_rng(seed).uniform(-2, 2, (5, 2))
    )


def test_a_ring_whose_order_changes_is_judged_against_the_winding_it_ends_in():
    # seed 34: the starts wind twice (m = 2); on the way an agent passes its neighbour and the
    # ring forms the pentagon (m = 1).  Judged against the initial winding this run had
    # t_c = NaN and a final error of 2π/5 = 1.257 rad.
    r = simulate(Scenario(VII_B, (0.0, 0.0), box_start(34), horizon=400.0), 34).record
    assert (r.winding_initial, r.winding) == (2, 1) and r.order_changed
    assert r.converged and 0.0 < r.t_c < 400.0
    assert r.final_angle_error < 1e-6  # 2π/5 to well within the 1 % of t_c
    assert r.accesses_before + r.accesses_after > r.accesses_before > 0


def test_sim_run_says_the_order_changed_and_still_reports_t_c(capsys):
    from deploy.cli import main

    pos = " ".join(f"{x!r},{y!r}" for x, y in box_start(34))
    argv = [
        "sim",
        "run",
        "--positions",
        pos,
        "--kappa",
        "0.2",
        "--alpha",
        "0.4",
        "--min-separation",
        "0",
        "--fresh-bearing",
        "off",
        "--horizon",
        "400",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "converged: t_c" in out and "final winding m=1 (initially 2)" in out


def test_runs_that_keep_their_order_are_unchanged():
    # the same box starts, seed 0 keeps its order: t_c is the one of the initial winding
    r = simulate(Scenario(VII_B, (0.0, 0.0), box_start(0), horizon=400.0), 0).record
    assert not r.order_changed and r.converged


def test_vii_b_steady_rate_is_measured_from_the_intervals():
    pl = run_planar(PaperSettings(), None)
    predicted = pl["freq_predicted_hz"]  # κ(α + 2π/N)/(2π/N) = 0.2637 Hz
    # Rule B on the formed ring repeats one interval: the measured rate is the formula's to
    # 0.1 %, while counting accesses over [t_c, T] is off by up to 2 %
    for f in pl["freq_per_agent_steady_hz"]:
        assert f == pytest.approx(predicted, rel=1e-3)


@pytest.mark.parametrize(
    ("first", "omega"), [("in_turn", "alpha_beta"), ("at_once", "alpha"), ("at_once", "alpha_beta")]
)
def test_start_up_conventions_agree_between_engines(first, omega):
    p = ControlParams(n=5, kappa=1.0, alpha=0.5, rule="A")
    seeds = tuple(range(4))
    kw = {"first_accesses": first, "t0_omega": omega}
    fast = run_batch(Batch(p, seeds, 12.0, engine="fast", **kw))
    ref = run_batch(Batch(p, seeds, 12.0, engine="reference", **kw))
    for f, r in zip(fast, ref, strict=True):
        assert f.t_c == pytest.approx(r.t_c, abs=1e-9)
        assert (f.accesses_before, f.accesses_after, f.waves, f.winding) == (
            r.accesses_before,
            r.accesses_after,
            r.waves,
            r.winding,
        )


def test_unsorted_starts_agree_between_engines():
    p = ControlParams(n=5, kappa=1.0, alpha=0.5, rule="B")
    seeds = tuple(range(6))
    fast = run_batch(Batch(p, seeds, 25.0, sort=False, engine="fast"))
    ref = run_batch(Batch(p, seeds, 25.0, sort=False, engine="reference"))
    for f, r in zip(fast, ref, strict=True):
        assert (f.winding_initial, f.winding, f.converged) == (
            r.winding_initial,
            r.winding,
            r.converged,
        )
        assert f.t_c == pytest.approx(r.t_c, abs=1e-9, nan_ok=True)
        assert f.accesses_before == r.accesses_before


def test_the_conventions_change_the_first_accesses_only():
    p = ControlParams(n=5, kappa=1.0, alpha=0.5, rule="A")
    a = run_batch(Batch(p, (0,), 5.0))[0]
    b = run_batch(Batch(p, (0,), 5.0, first_accesses="at_once"))[0]
    assert a.initial_angles == b.initial_angles and a.accesses_before != b.accesses_before


def test_rule_a_rate_after_t_c_comes_in_waves():
    """On the default 100 starts Rule A ends with 1, 2 or 3 waves of accesses (23 / 58 / 19
    runs); each wave adds about 150 Hz to the fleet's rate after t_c."""
    p = ControlParams(n=5, kappa=1.0, alpha=0.5, rule="A")
    recs = run_batch(Batch(p, tuple(range(100)), 25.0))
    assert Counter(r.waves for r in recs) == {1: 23, 2: 58, 3: 19}
    for r in recs:
        assert 135.0 * r.waves <= r.freq_after_hz <= 165.0 * r.waves


def test_sequential_start_moves_rule_a_access_counts():
    p = ControlParams(n=5, kappa=1.0, alpha=0.5, rule="A")
    seeds = tuple(range(5))
    snap = run_batch(Batch(p, seeds, 12.0))
    seq = run_batch(Batch(p, seeds, 12.0, t0="sequential"))
    assert Batch(p, seeds, t0="sequential").resolved_engine() == "reference"
    assert all(r.converged for r in snap + seq)
    assert [r.accesses_before for r in snap] != [r.accesses_before for r in seq]


def test_the_minimum_dwell_binds_for_rule_a_at_n_20_only():
    b20 = run_batch(Batch(params_for("A", 20), (0, 1), 60.0))
    b5 = run_batch(Batch(replace(params_for("A", 5)), (0, 1), 25.0))
    assert all(r.dwell_binds > 0 and r.min_interval == pytest.approx(1e-3) for r in b20)
    assert dwell_binds(b20)["share"] > 0.0 and dwell_binds(b20)["runs"] == 2
    assert dwell_binds(b5) == {"binds": 0, "share": 0.0, "runs": 0}


def test_the_figures_trace_is_the_float64_array_arithmetic():
    # circle_trace in Python floats equals the same steps on float64 arrays, bit for bit
    p = params_for("A", 5)
    b = Batch(p, (0,), 10.0)
    tr = circle_trace(b, 0)
    _, log = circle_log(b, 0)
    th, ti, om = initial_angles(0, 5), np.zeros(5), np.full(5, p.kappa * p.alpha)
    rows = []
    for t, agent, beta_hat, _ in log:
        k = int(agent) - 1
        th[k] += om[k] * (t - ti[k])
        ti[k], om[k] = t, p.kappa * (p.alpha + beta_hat)
        now = th + om * (t - ti)
        rows.append(np.mod(np.roll(now, -1) - now, 2.0 * math.pi))
    assert len(rows) > 100 and tr.t == log[:, 0].tolist()
    assert np.array_equal(np.array(tr.beta), np.array(rows))
