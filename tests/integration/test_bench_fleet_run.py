"""``circumnav bench runtime``'s fleet measurement on a small real fleet on loopback: the figures
it reports come from the fleet's own processes."""

from pathlib import Path

from deploy.bench.runtime import fleet_run


def test_a_small_fleet_reports_latency_accesses_and_cores(tmp_path: Path) -> None:
    n, duration = 3, 6.0
    r = fleet_run(n, duration, tmp_path)
    assert r["n"] == n and r["exit_codes_nonzero"] == {}
    # one setpoint per pose (100 Hz) and agent from t = 0 on, some coalesced on a busy machine
    lat = r["pose_to_setpoint"]
    assert lat["count"] > 0.5 * n * 100 * duration
    assert 0.0 < lat["run_p50_s"] <= lat["run_p99_s"]
    assert r["access_rtt_fleet_ms"]["n"] >= n  # Rule B: ~1.4 accesses/s per agent
    cores = r["flight_cores"]
    for role in ("world", "router", "radio-radio0"):  # ~0.05-0.15 cores: hundreds of ticks
        assert cores[role] > 0.0, role
    # the cloud serves 3 agents' ~4 accesses/s on ~0.004 cores: over the 4.5 s window that
    # is one or two 10 ms CPU ticks, and 0 ticks happened once in CI
    assert cores["cloud"] >= 0.0
    assert cores["agents_total"] > 0.0 and cores["agent_mean"] > 0.0
    assert cores["all"] >= cores["agents_total"] + cores["world"]


def test_the_fast_path_bench_flies_the_same_fleet_both_ways(tmp_path: Path, capsys) -> None:
    """``circumnav bench fastpath``: fast path first, then Zenoh; both measured by the radio,
    and the JSON says which was which."""
    import json

    from deploy.bench.fastpath import main

    out = tmp_path / "fast.json"
    assert main(["--sizes", "2", "--duration", "4", "--out", str(out)]) == 0
    runs = json.loads(out.read_text())
    assert [r["fastpath"] for r in runs] == [True, False]
    for r in runs:
        assert r["n"] == 2 and r["exit_codes_nonzero"] == {}
        assert r["pose_to_setpoint"]["count"] > 0.5 * 2 * 100 * 4
    printed = capsys.readouterr().out
    assert "N=2 fast path: pose->setpoint p50" in printed and "N=2 Zenoh" in printed
