"""The compiled fast path gives the plain core's event times to round-off."""

import numpy as np
import pytest

from agent.core.params import ControlParams
from world.sim.experiment import Batch, fast_args, initial_angles, run_batch, scenario_for
from world.sim.fast import RULE_A, RULE_B, run_circle
from world.sim.reference import simulate


@pytest.mark.parametrize(("rule", "code"), [("A", RULE_A), ("B", RULE_B)])
@pytest.mark.parametrize("seed", [0, 11, 42])
def test_access_times_agree_to_round_off(rule, code, seed):
    p = ControlParams(n=5, kappa=1.0, alpha=0.5, rule=rule)
    b = Batch(p, (seed,), 25.0)
    ref = simulate(scenario_for(b, seed), seed, trace=True)
    log_ref = np.array([(t, i, bh, tn) for t, i, bh, _, tn in ref.trace.access_log])
    ka, gamma = fast_args(p)
    om0 = np.full(5, p.kappa * p.alpha)
    st, log = run_circle(
        initial_angles(seed, 5),
        om0,
        1.0,
        0.5,
        code,
        25.0,
        p.min_dwell,
        False,
        ka,
        gamma,
        len(log_ref),
    )
    # same agents in the same order, every access time within 1e-9 s (round-off of the
    # angle arithmetic vs the unit-vector arithmetic, accumulated over thousands of events)
    assert np.array_equal(log[:, 1], log_ref[:, 1])
    assert np.max(np.abs(log[:, 0] - log_ref[:, 0])) < 1e-9
    assert np.max(np.abs(log[:, 3] - log_ref[:, 3])) < 1e-9
    assert np.max(np.abs(log[:, 2] - log_ref[:, 2])) < 1e-9
    r = ref.record
    assert st[0] == pytest.approx(r.t_c, abs=1e-9)
    assert (st[1], st[2], st[3]) == (r.accesses_before, r.accesses_after, r.measurements)


@pytest.mark.parametrize("rule", ["A", "B"])
def test_batch_records_match_between_engines(rule):
    p = ControlParams(rule=rule)
    seeds = tuple(range(6))
    fast = run_batch(Batch(p, seeds, 15.0, engine="fast"))
    ref = run_batch(Batch(p, seeds, 15.0, engine="reference"))
    for f, r in zip(fast, ref, strict=True):
        assert f.seed == r.seed and f.winding == r.winding
        assert f.t_c == pytest.approx(r.t_c, abs=1e-9, nan_ok=True)
        assert (f.accesses_before, f.accesses_after, f.measurements, f.events) == (
            r.accesses_before,
            r.accesses_after,
            r.measurements,
            r.events,
        )
        assert f.initial_angles == pytest.approx(r.initial_angles, abs=1e-12)


def test_fast_engine_refuses_what_it_does_not_model():
    with pytest.raises(ValueError, match="reference"):
        Batch(ControlParams(rule="B"), (0,), download_age=0.05, engine="fast").resolved_engine()
