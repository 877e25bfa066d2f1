"""``circumnav bench runtime --quick`` end to end on loopback, run once for the module: every
section once on one side of the A/B (``zenoh_default``, whose overrides must reach every
process), the figures it reports coming from the fleet's own processes.

The A/B across several sides (the sides' controls, the medians, the ratios to the first side
and the table's rows) is pure and checked in tests/unit/test_bench_ab.py; the fleet floor's
other variants (the config's controls, Zenoh's callback, express on the pools) and the
access measurements through the router are checked in test_bench_fleet_floor.py and
test_bench_transport_floor.py."""

from __future__ import annotations

import json
from typing import Any

import psutil
import pytest

pytestmark = [pytest.mark.integration, pytest.mark.small_fleet]
N, DURATION = 3, 3.0  # the quick plan's fleet size and flight [s]
SIDE = "zenoh_default"
ZENOH_DEFAULTS = {"express": False, "priority": "data", "drop_poses": False}


def _ours() -> set[int]:
    """This process's descendants but multiprocessing's resource tracker (started with the
    first spawned process, it lives as long as this one)."""
    return {
        p.pid
        for p in psutil.Process().children(recursive=True)
        if "resource_tracker" not in " ".join(p.cmdline())
    }


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], str, set[int]]:
    """(the JSON written, what the console printed, the processes it left behind)."""
    import contextlib
    import io

    from deploy.cli import main

    out = tmp_path_factory.mktemp("bench") / "bench.json"
    before, printed = _ours(), io.StringIO()
    args = ["bench", "runtime", "--quick", "--sizes", str(N), "--duration", str(DURATION)]
    with contextlib.redirect_stdout(printed):
        assert main([*args, "--sides", SIDE, "--out", str(out)]) == 0
    return json.loads(out.read_text()), printed.getvalue(), _ours() - before


def test_the_quick_bench_runs_every_section_and_prints_its_table(bench) -> None:
    res, printed, left = bench
    assert not left, f"processes left behind: {left}"
    assert res["plan"]["variants"] == [SIDE] and res["plan"]["sizes"] == [N]
    assert res["sides"] == {SIDE: {"qos": ZENOH_DEFAULTS, "zenoh_runtime": "single"}}
    for key in ("qos_ab", "fleet_floor_ab"):
        (ab,) = res[key]
        assert ab["n"] == N and [r["variant"] for r in ab["runs"]] == [SIDE]
        assert 0.0 < ab[SIDE]["p50_ms"] <= ab[SIDE]["p99_ms"] and ab[SIDE]["cores"] > 0.0
        assert ab[f"ratio_over_{SIDE}"] == {}  # one side: nothing to compare it with
    assert "pose -> setpoint [ms] on each side of the A/B" in printed
    rows = [line.split()[:3] for line in printed.splitlines()]
    assert [str(N), "floor", SIDE] in rows and [str(N), "fleet", SIDE] in rows


def test_the_cloud_alone_serves_checked_accesses_over_its_direct_link(bench) -> None:
    res, _, _ = bench
    (iso,) = res["isolation_variants"]
    assert iso["direct_link"] is True and iso == res["isolation"]
    assert iso["samples"] == res["plan"]["samples"]  # each one a row read and an acked upload
    assert 0.0 < iso["access_rtt_p50_ms"] <= iso["access_rtt_p99_ms"]
    assert iso["throughput_accesses_per_s"] > 0 and iso["cloud_cpu_per_access_us"] > 0
    # every latency sample of the bare server is a completed download + acknowledged upload
    (floor,) = res["transport_floor"]
    assert floor["direct"] is True
    assert 0.0 < floor["access_rtt_p50_ms"] <= floor["access_rtt_p99_ms"]
    assert floor["throughput_accesses_per_s"] > 0 and floor["server_cpu_per_access_us"] > 0
    (cap,) = res["capacity"]["runs"]
    assert cap == res["capacity"]["best"] and cap["error_count"] == 0, cap["errors"]
    assert cap["agents_in_flight"] == 4 and cap["accesses"] > 4


def test_the_fleet_floor_carries_every_pose_to_a_command_at_zenohs_defaults(bench) -> None:
    res, _, _ = bench
    (r,) = res["fleet_floor"]
    assert r["n"] == N and r["undecodable"] == 0 and r["in_callback"] is False
    assert r["qos"] == ZENOH_DEFAULTS and r["zenoh_runtime"] == "single"
    # N agents x 100 poses/s over the floor's window: every pose answered by one command (a
    # loaded machine may coalesce a few: the echo answers only the newest waiting pose)
    assert 0.8 * r["commands_expected"] <= r["commands"] <= r["commands_expected"] + N * 2
    assert r["commands_expected"] == round(N * 100 * res["plan"]["floor_s"])
    assert 0.0 < r["pose_to_command_p50_ms"] <= r["pose_to_command_p99_ms"]
    assert r["pose_to_command_max_ms"] < 1000.0  # no backlog: the chain keeps up at n = 3
    cores = r["cores"]
    # CPU times come in 10 ms clock ticks: a lightly loaded role may show none
    assert all(cores[k] >= 0.0 for k in ("mocap", "router", "sink", "agents_total"))
    assert cores["all"] > 0.0
    assert cores["all"] >= cores["agents_total"] + cores["router"] - 1e-9


def test_the_fleet_reports_latency_accesses_and_cores_of_its_own_processes(bench) -> None:
    res, _, _ = bench
    (r,) = res["fleet"]
    # the side's overrides reached the fleet: Zenoh's default priority, not the config's
    assert r["n"] == N and r["duration_s"] == DURATION and r["exit_codes_nonzero"] == {}
    assert r["qos"] == ZENOH_DEFAULTS and r["zenoh_runtime"] == "single"
    # one setpoint per pose (100 Hz) and agent from t = 0 on, some coalesced on a busy machine;
    # a side that loses messages fails here
    lat = r["pose_to_setpoint"]
    assert lat["count"] > 0.5 * N * 100 * DURATION
    assert 0.0 < lat["run_p50_s"] <= lat["run_p99_s"]
    # Rule B at κ = 1, α = 0.5: ~1.2 accesses/s per agent, and one at t = 0
    assert r["access_rtt_fleet_ms"]["n"] >= N
    cores = r["flight_cores"]
    for role in ("world", "router", "radio-radio0"):  # ~0.05-0.15 cores: tens of ticks
        assert cores[role] > 0.0, role
    # the cloud serves 3 agents' ~4 accesses/s on ~0.004 cores: over the window that is at
    # most a few 10 ms CPU ticks, possibly none
    assert cores["cloud"] >= 0.0
    assert cores["agents_total"] > 0.0 and cores["agent_mean"] > 0.0
    assert cores["all"] >= cores["agents_total"] + cores["world"]
