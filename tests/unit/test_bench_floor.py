"""The statistics of ``circumnav bench runtime``: the machine floor, quantiles, cores, and the
A/B summary of Zenoh's latency controls."""

import math

import pytest

from deploy.bench.common import machine_floor, residual_wait_quantile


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
    from deploy.bench.common import quantiles_ms

    # 200 accesses of a fleet: 197 at 2 ms, then 5, 9 and 30 ms.  Nearest rank: the p99 is
    # the 198th of 200 (ceil(0.99 * 200)), the 3rd slowest, with 1 % of the samples above it
    q = quantiles_ms([0.002] * 197 + [0.005, 0.009, 0.030])
    assert q["n"] == 200 and q["p50"] == pytest.approx(2.0)
    assert q["p99"] == pytest.approx(5.0) and q["max"] == pytest.approx(30.0)
    assert quantiles_ms([])["n"] == 0


def test_quantiles_are_nearest_rank_like_the_radios_latency_window():
    from deploy.bench.common import pct
    from radio.watchdog import LatencyWindow

    xs = [0.001 * k for k in (7, 1, 9, 3, 3, 12, 5, 8, 2, 30, 4)]
    w = LatencyWindow()
    for x in xs:
        w.add(x)
    for q in (0.0, 0.25, 0.5, 0.9, 0.99, 1.0):
        assert pct(xs, q) == pytest.approx(w.percentile(100.0 * q)), q
    assert math.isnan(pct([], 0.5))


def test_flight_cores_are_cpu_seconds_per_second_of_the_window():
    from deploy.bench.common import cores

    cpu0 = {"world": 1.0, "radio-radio0": 2.0, "agent-1": 0.5, "agent-2": 0.7, "gone": 1.0}
    cpu1 = {"world": 2.5, "radio-radio0": 2.6, "agent-1": 0.8, "agent-2": 1.2, "late": 3.0}
    c = cores(cpu0, cpu1, 2.0)  # a process seen at only one end is left out
    assert c["world"] == pytest.approx(0.75) and c["radio-radio0"] == pytest.approx(0.3)
    assert c["agents_total"] == pytest.approx(0.4) and c["agent_mean"] == pytest.approx(0.2)
    assert c["all"] == pytest.approx(1.45)
    assert "gone" not in c and "late" not in c and "agent-1" not in c


def test_quantile_interval_is_the_textbook_one_and_says_when_it_cannot_bound():
    from deploy.bench.common import quantile_ci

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

    from deploy.bench.common import quantile_ci

    rng = random.Random(7)
    trials, hits = 300, 0
    for _ in range(trials):  # uniform samples: the true p99 is 0.99
        lo, hi = quantile_ci([rng.random() for _ in range(500)], 0.99)
        assert lo is not None and hi is not None
        hits += lo <= 0.99 <= hi
    # nominal 95 % (the order-statistic interval is conservative); 300 trials: sd 1.3 %
    assert hits / trials >= 0.91


def test_the_ab_summary_takes_medians_over_rounds_and_ratios_to_the_first_side():
    from deploy.bench.runtime import compare

    points = [
        {"variant": "qos", "p50_ms": 1.0, "p99_ms": 4.0, "cores": 1.0},
        {"variant": "zenoh_default", "p50_ms": 2.0, "p99_ms": 9.0, "cores": 1.2},
        {"variant": "qos", "p50_ms": 3.0, "p99_ms": 6.0, "cores": 1.4},
        {"variant": "zenoh_default", "p50_ms": 2.0, "p99_ms": 11.0, "cores": None},
    ]
    ab = compare(5, points, ("qos", "zenoh_default"))
    assert ab["target_p99_ms"] == 5.0 and ab["runs"] == points
    assert ab["qos"] == {"p50_ms": 2.0, "p99_ms": 5.0, "cores": pytest.approx(1.2)}
    assert ab["zenoh_default"] == {"p50_ms": 2.0, "p99_ms": 10.0, "cores": 1.2}  # None left out
    ratio = ab["ratio_over_qos"]["zenoh_default"]
    assert ratio["p99_ms"] == pytest.approx(2.0) and ratio["cores"] == pytest.approx(1.0)
    assert list(ab["ratio_over_qos"]) == ["zenoh_default"]


def test_the_sides_are_the_configs_controls_zenohs_defaults_and_express_on_zenohs_pools():
    from deploy.base.config import QosSection
    from deploy.bench.common import ZENOH_DEFAULTS
    from deploy.bench.runtime import Plan, _side

    assert _side("qos") == (QosSection(), "single")
    assert _side("zenoh_default") == (ZENOH_DEFAULTS, "single")
    express, runtime = _side("express")
    assert express.express and runtime == "pools"
    assert (express.priority, express.drop_poses) == (QosSection().priority, True)
    assert _side("qos_pools") == (QosSection(), "pools")
    assert Plan().variants == ("qos", "zenoh_default", "express")


def test_the_floor_refuses_express_on_one_zenoh_thread_as_the_config_does():
    from deploy.base.config import QosSection
    from deploy.bench.fleet_floor import fleet_floor

    with pytest.raises(ValueError, match="pools"):
        fleet_floor(2, qos=QosSection(express=True), runtime="single")
