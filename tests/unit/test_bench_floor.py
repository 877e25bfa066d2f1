"""The machine-floor figure of ``circumnav bench runtime``."""

import pytest

from deploy.bench.runtime import machine_floor, residual_wait_quantile


def test_one_stall_of_100_ms_a_second_puts_the_random_instant_p99_at_90_ms():
    # 10 % of the time is stalled; 1 % of instants wait more than 100 - 90 ms
    assert residual_wait_quantile([0.1], 1.0, 0.99) == pytest.approx(0.09, abs=1e-9)


def test_short_stalls_cover_less_than_one_percent_and_leave_no_wait():
    assert residual_wait_quantile([0.001] * 5, 1.0, 0.99) == pytest.approx(0.0, abs=1e-9)
    assert residual_wait_quantile([], 1.0, 0.99) == 0.0


def test_the_quantile_grows_with_the_stalls():
    qs = [residual_wait_quantile([s] * 3, 2.0, 0.99) for s in (0.02, 0.05, 0.2)]
    assert qs == sorted(qs) and qs[-1] < 0.2


def test_probe_reports_its_figures():
    f = machine_floor(0.3)
    assert f["wakeups"] > 10 and f["duration_s"] >= 0.3
    assert 0.0 <= f["random_wait_p99_ms"] <= f["oversleep_max_ms"] + 1e-9


def test_fleet_quantiles_pool_every_access():
    from deploy.bench.runtime import _quantiles_ms

    # 200 accesses of a fleet: 198 at 2 ms, one at 9 ms, one at 30 ms -> p99 is the 2nd slowest
    q = _quantiles_ms([0.002] * 198 + [0.009, 0.030])
    assert q["n"] == 200 and q["p50"] == pytest.approx(2.0)
    assert q["p99"] == pytest.approx(9.0) and q["max"] == pytest.approx(30.0)
    assert _quantiles_ms([])["n"] == 0


def test_flight_cores_are_cpu_seconds_per_second_of_the_window():
    from deploy.bench.runtime import _cores

    cpu0 = {"world": 1.0, "radio-radio0": 2.0, "agent-1": 0.5, "agent-2": 0.7, "gone": 1.0}
    cpu1 = {"world": 2.5, "radio-radio0": 2.6, "agent-1": 0.8, "agent-2": 1.2, "late": 3.0}
    c = _cores(cpu0, cpu1, 2.0)  # a process seen at only one end is left out
    assert c["world"] == pytest.approx(0.75) and c["radio-radio0"] == pytest.approx(0.3)
    assert c["agents_total"] == pytest.approx(0.4) and c["agent_mean"] == pytest.approx(0.2)
    assert c["all"] == pytest.approx(1.45)
    assert "gone" not in c and "late" not in c and "agent-1" not in c


def test_quantile_interval_is_the_textbook_one_and_says_when_it_cannot_bound():
    from deploy.bench.runtime import quantile_ci

    # the median of 100 samples: order statistics 40 and 61 (coverage 96.5 %)
    assert quantile_ci([float(k) for k in range(1, 101)], 0.5) == (40.0, 61.0)
    # a p99 from a 20 s flight of 5 (~150 accesses) has no upper bound at 95 %; 400 do
    assert quantile_ci([float(k) for k in range(1, 151)], 0.99)[1] is None
    lo, hi = quantile_ci([float(k) for k in range(1, 401)], 0.99)
    assert lo is not None and hi is not None and lo < 396 <= hi <= 400
    assert quantile_ci([], 0.99) is None
    assert quantile_ci([1.0], 0.5) == (None, None)


def test_quantile_interval_covers_the_true_p99():
    import random

    from deploy.bench.runtime import quantile_ci

    rng = random.Random(7)
    trials, hits = 300, 0
    for _ in range(trials):  # uniform samples: the true p99 is 0.99
        lo, hi = quantile_ci([rng.random() for _ in range(500)], 0.99)
        assert lo is not None and hi is not None
        hits += lo <= 0.99 <= hi
    # nominal 95 % (the order-statistic interval is conservative); 300 trials: sd 1.3 %
    assert hits / trials >= 0.91
