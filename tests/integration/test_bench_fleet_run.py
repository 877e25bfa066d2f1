"""``circumnav bench runtime``'s fleet measurement on a small real fleet on loopback: the figures
it reports come from the fleet's own processes."""

from pathlib import Path

from deploy.bench.runtime import fleet_run


def test_a_small_fleet_reports_latency_accesses_and_cores(tmp_path: Path) -> None:
    n, duration = 3, 6.0
    r = fleet_run(n, duration, tmp_path, {"zenoh.qos.priority": "data"})
    assert r["n"] == n and r["exit_codes_nonzero"] == {} and r["qos"]["priority"] == "data"
    # one setpoint per pose (100 Hz) and agent from t = 0 on, some coalesced on a busy machine
    lat = r["pose_to_setpoint"]
    assert lat["count"] > 0.5 * n * 100 * duration
    assert 0.0 < lat["run_p50_s"] <= lat["run_p99_s"]
    assert r["access_rtt_fleet_ms"]["n"] >= n  # Rule B: ~1.4 accesses/s per agent
    cores = r["flight_cores"]
    for role in ("world", "router", "radio-radio0"):  # ~0.05-0.15 cores: hundreds of ticks
        assert cores[role] > 0.0, role
    # the cloud serves 3 agents' ~4 accesses/s on ~0.004 cores: over the 4.5 s window that
    # is at most a few 10 ms CPU ticks, possibly none
    assert cores["cloud"] >= 0.0
    assert cores["agents_total"] > 0.0 and cores["agent_mean"] > 0.0
    assert cores["all"] >= cores["agents_total"] + cores["world"]


def test_the_quick_bench_runs_end_to_end_on_every_side(tmp_path: Path, capsys) -> None:
    """``circumnav bench runtime --quick``: every section once; the JSON carries the A/B of
    Zenoh's latency controls (the three default sides) for the fleet and its floor, and the
    console prints the table."""
    import json

    from deploy.cli import main

    out = tmp_path / "bench.json"
    sides = ["qos", "zenoh_default", "express"]
    assert (
        main(
            [
                "bench",
                "runtime",
                "--quick",
                "--sizes",
                "2",
                "--duration",
                "4",
                "--sides",
                ",".join(sides),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    res = json.loads(out.read_text())
    assert list(res["sides"]) == sides
    assert res["sides"]["zenoh_default"]["qos"] == {
        "express": False,
        "priority": "data",
        "drop_poses": False,
    }
    assert res["sides"]["express"] == {
        "qos": {**res["sides"]["qos"]["qos"], "express": True},
        "zenoh_runtime": "pools",
    }
    assert [i["direct_link"] for i in res["isolation_variants"]] == [True]
    assert res["capacity"]["best"]["error_count"] == 0
    for key in ("qos_ab", "fleet_floor_ab"):
        (ab,) = res[key]
        assert ab["n"] == 2 and [r["variant"] for r in ab["runs"]] == sides
        for side in sides:  # every figure measured on every side
            assert 0.0 < ab[side]["p50_ms"] <= ab[side]["p99_ms"] and ab[side]["cores"] > 0.0
        for side in sides[1:]:
            ratio = ab["ratio_over_qos"][side]["p99_ms"]
            assert ratio == ab[side]["p99_ms"] / ab["qos"]["p99_ms"]
    # each run carried the poses: one setpoint (command) per pose (100 Hz) and agent, some
    # coalesced on a busy machine; a side that loses messages fails here
    assert all(r["samples"] > 0.5 * 2 * 100 * 4 for r in res["qos_ab"][0]["runs"])
    floor_s = res["plan"]["floor_s"]
    assert all(r["samples"] > 0.5 * 2 * 100 * floor_s for r in res["fleet_floor_ab"][0]["runs"])
    assert all(r["exit_codes_nonzero"] == {} for r in res["qos_ab"][0]["runs"])
    assert res["fleet"][0]["qos"] == res["sides"]["qos"]["qos"]
    printed = capsys.readouterr().out
    assert "pose -> setpoint [ms] on each side of the A/B" in printed
    rows = [line.split()[:3] for line in printed.splitlines()]
    for chain in ("floor", "fleet"):
        assert all(["2", chain, side] in rows for side in sides)
