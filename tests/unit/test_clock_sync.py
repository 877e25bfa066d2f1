"""Clock synchronisation to the world's clock (Cristian's algorithm, minimum-delay filter)."""

import math

import numpy as np
import pytest

from agent.clock_sync import ClockSample, estimate


def round_trips(delta, n, rng, base=0.0003, jitter=0.002):
    """Local clock = world clock + delta; legs of base + exponential jitter each (asymmetric)."""
    out, t = [], 10.0
    for _ in range(n):
        up, down = base + rng.exponential(jitter), base + rng.exponential(jitter)
        sent = t + delta
        server = t + up
        received = t + up + down + delta
        out.append(ClockSample(sent, server, received))
        t += 0.01
    return out


@pytest.mark.parametrize("delta", [0.06, -0.04, 0.0, 1.5])
def test_the_offset_is_found_within_the_error_bound(delta):
    rng = np.random.default_rng(7)
    est = estimate(round_trips(delta, 16, rng), max_rtt=0.02)
    assert est is not None and est.samples == 16
    assert abs(est.offset - (-delta)) <= est.error_bound + 1e-12  # Cristian's bound holds
    assert est.error_bound < 0.002  # the fastest of 16 round trips is short


def test_the_fastest_round_trip_wins_even_when_asymmetric():
    slow = ClockSample(0.0, 0.009, 0.010)  # 9 ms up, 1 ms down: midpoint off by 4 ms
    fast = ClockSample(1.0, 1.0004, 1.0008)
    est = estimate([slow, fast], max_rtt=0.02)
    assert est.offset == pytest.approx(fast.offset) and est.error_bound == pytest.approx(0.0004)


def test_no_trusted_round_trip_leaves_the_clock_alone():
    assert estimate([], 0.02) is None
    assert estimate([ClockSample(0.0, 0.05, 0.1)], max_rtt=0.02) is None  # 100 ms: too slow
    assert estimate([ClockSample(0.0, math.nan, 0.001), ClockSample(1.0, 1.0, 0.9)], 0.02) is None


def test_the_tracker_slews_to_the_fastest_round_trip_and_never_runs_back():
    from agent.clock_sync import ClockTracker

    start = estimate([ClockSample(0.0, 0.012, 0.016)], max_rtt=0.02)  # 16 ms: 4 ms off
    assert start is not None and start.offset == pytest.approx(0.004)
    tr = ClockTracker(start, [], max_rtt=0.02, slew_rate=0.002)
    assert tr.offset(1.0) == pytest.approx(0.004) and tr.error_bound == pytest.approx(0.008)
    assert tr.add(ClockSample(2.0, 2.0003, 2.0006))  # 0.6 ms, symmetric: the true offset 0
    assert tr.target == pytest.approx(0.0) and tr.error_bound == pytest.approx(0.0003)
    readings, t = [], 1.0
    while t < 5.0:
        t += 0.01
        readings.append(t + tr.offset(t))
    # mission time runs forward at 1 - 0.2 % at the slowest, and reaches the target in 2 s
    steps = np.diff(readings)
    assert steps.min() >= 0.01 * (1 - 0.002) - 1e-12
    assert tr.offset(3.5) == pytest.approx(0.0, abs=1e-9) and tr.slewed == pytest.approx(0.004)


def test_the_tracker_keeps_the_best_of_its_window_and_ignores_slow_or_broken_trips():
    from agent.clock_sync import WINDOW, ClockTracker

    tr = ClockTracker(None, [], max_rtt=0.02, slew_rate=0.002)
    assert tr.offset(0.0) == 0.0 and tr.error_bound == math.inf  # nothing yet: the local clock
    assert not tr.add(ClockSample(0.0, 0.05, 0.1))  # 100 ms: not trusted
    assert not tr.add(ClockSample(0.0, math.nan, 0.001))
    assert tr.rejected == 2 and tr.target == 0.0
    tr.add(ClockSample(1.0, 1.0105, 1.001))  # 1 ms round trip: offset +10 ms
    for k in range(WINDOW - 1):  # slower ones after it do not replace it
        tr.add(ClockSample(2.0 + k, 2.0 + k + 0.004, 2.0 + k + 0.005))
    assert tr.target == pytest.approx(0.010)
    tr.add(ClockSample(40.0, 40.004, 40.005))  # the 1 ms one leaves the window
    assert tr.target == pytest.approx(0.0015) and tr.error_bound == pytest.approx(0.0025)
    with pytest.raises(ValueError, match="slew_rate"):
        ClockTracker(None, [], max_rtt=0.02, slew_rate=1.5)
