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
