"""The network-fault suite: each scenario of deploy/faults/, checked for the mission and for
the data, and compared with a baseline flown the same way (its pure helpers are tested in
test_fault_analysis.py).

The faults that need only link models fly on the virtual clock (seconds each), the others on a
real fleet of processes on loopback (slow).  A scenario test asserts every check of its row
except the *known gaps* listed with it (behaviours the system does not have yet): when one
fails the test is reported as xfail with the numbers, when it holds the test passes.  The
data check (no acknowledged row lost) and the fault's mechanics are never known gaps.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import pytest

from agent.core.geometry import TWO_PI
from deploy.faults import (
    analysis,
    checks,
    cloud_agents,
    configs,
    runner,
    settings,
    vehicles,
)
from deploy.faults.results import FaultResult

# =========================================================================== scenarios


def judge(
    row: FaultResult,
    table: list[FaultResult],
    *mission: str,
    known: Mapping[str, str] | None = None,
) -> None:
    """Record the row; assert the mission checks exist, every non-gap check holds and no
    acknowledged row was lost; report failed known gaps as xfail."""
    table.append(row)
    if row.outcome == "skip":  # only the real partition: no network namespace on this machine
        # a scenario that could not run proves nothing: a failure, here as in CI
        pytest.fail(
            f"{row.fault} could not run: {row.notes} (it creates network namespaces "
            "and a veth pair: root or CAP_NET_ADMIN; deselect it with -k 'not netns')"
        )
    for name in (*mission, "data", "processes"):
        row.check(name)  # KeyError if the scenario lost one of its assertions
    gaps = known or {}
    hard = [c for c in row.failed() if c.name not in gaps]
    assert not hard, f"{row.fault}:\n" + "\n".join(f"  {c.name}: {c.detail}" for c in hard)
    assert row.data_lost == 0
    assert row.extra_accesses is not None  # compared with the baseline: the cost is recorded
    soft = [c for c in row.failed() if c.name in gaps]
    if soft:
        pytest.xfail("; ".join(f"known gap {c.name} ({gaps[c.name]}): {c.detail}" for c in soft))


def test_cloud_loss(fault_virtual_baseline, fault_out, fault_table):
    row = cloud_agents.cloud_loss(settings.SEED, fault_out, fault_virtual_baseline)
    assert row.run == "virtual"
    judge(row, fault_table, "formation", "drops_counted")


def test_cloud_burst(fault_virtual_baseline, fault_out, fault_table):
    row = cloud_agents.cloud_burst(settings.SEED, fault_out, fault_virtual_baseline)
    assert row.run == "virtual"
    judge(row, fault_table, "formation", "drops_counted")


@pytest.mark.slow
@pytest.mark.fleet
@pytest.mark.integration
def test_cloud_kill(fault_baseline, fault_out, fault_table):
    row = cloud_agents.cloud_kill(settings.SEED, fault_out, fault_baseline)
    judge(
        row,
        fault_table,
        "formation",
        "acked_rows_survive",
        "timeouts_counted",
        "ride_out",
        "death_seen",
        "restarted",
        "recovered",
    )
    assert math.isfinite(row.recovery_s)


@pytest.mark.slow
@pytest.mark.fleet
@pytest.mark.integration
def test_agent_restart(fault_baseline, fault_out, fault_table):
    row = cloud_agents.agent_restart(settings.SEED, fault_out, fault_baseline)
    judge(
        row,
        fault_table,
        "formation",
        "neighbour_left_joined",
        "rejoined_from_cloud",
        "death_seen",
        "restarted",
        "recovered",
    )


@pytest.mark.slow
@pytest.mark.fleet
@pytest.mark.integration
def test_supervised_world(fault_baseline, fault_out, fault_table):
    from deploy.faults import supervised

    row = supervised.supervised_world(settings.SEED, fault_out, fault_baseline)
    judge(row, fault_table, "formation", "death_seen", "restarted", "no_jump", "recovered")


@pytest.mark.slow
@pytest.mark.fleet
@pytest.mark.integration
def test_agent_leave(fault_baseline, fault_out, fault_table):
    from deploy.faults import membership

    row = membership.agent_leave(settings.SEED, fault_out, fault_baseline)
    judge(row, fault_table, "square", "ring_without_victim", "access_rate", "victim_landed")


def test_agent_partition(fault_virtual_baseline, fault_out, fault_table):
    row = cloud_agents.agent_partition(settings.SEED, fault_out, fault_virtual_baseline)
    assert row.run == "virtual"
    judge(
        row, fault_table, "formation", "cut_counted", "ride_out", "others_undisturbed", "recovered"
    )


@pytest.mark.slow
@pytest.mark.fleet
@pytest.mark.integration
def test_agent_netns(fault_baseline, fault_out, fault_table):
    row = cloud_agents.agent_netns(settings.SEED, fault_out, fault_baseline)
    judge(
        row, fault_table, "formation", "vehicle_held", "follower_told", "no_collision", "recovered"
    )


def test_radio_loss(fault_virtual_baseline, fault_out, fault_table):
    row = vehicles.radio_loss(settings.SEED, fault_out, fault_virtual_baseline)
    assert row.run == "virtual"
    judge(row, fault_table, "formation", "kept_flying", "spacing_kept")


@pytest.mark.slow
@pytest.mark.fleet
@pytest.mark.integration
def test_radio_cut(fault_baseline, fault_out, fault_table):
    row = vehicles.radio_cut(settings.SEED, fault_out, fault_baseline)
    judge(
        row,
        fault_table,
        "formation",
        "hold_after_0.5s",
        "land_after_2s",
        "watchdog_counted",
        "link_loss_reported",
        "agent_knows",
        "vehicles_back",
        "formation_back",
    )


def test_mocap(fault_virtual_baseline, fault_out, fault_table):
    row = vehicles.mocap(settings.SEED, fault_out, fault_virtual_baseline)
    assert row.run == "virtual"
    judge(row, fault_table, "formation", "estimates_bounded", "gaps_seen")


def test_clock_offset(fault_virtual_baseline, fault_out, fault_table):
    row = vehicles.clock_offset(settings.SEED, fault_out, fault_virtual_baseline)
    assert row.run == "virtual"
    judge(
        row,
        fault_table,
        "formation_synced_run",
        "beta_hat_bias",
        "formation_bias",
        "offsets_estimated",
        "mitigated",
    )


@pytest.mark.slow
@pytest.mark.fleet
@pytest.mark.integration
def test_the_virtual_fleet_flies_as_the_processes_do(fault_baseline, fault_virtual_baseline):
    """Same config and seed, no fault: the process flight and the virtual one end on the
    circle (p90 errors over the last TAIL_S within half the suite's tolerance) and access the
    cloud at the same steady rate (the fleet's mean over t >= 12 s within 10 %: one agent
    phase-locked by the separation guard, cloud_agents.PHASE_LOCK, moves it by 6 %).  Their
    starts differ: the processes' first queries wait 0.1-0.6 s for Zenoh's routes, so those
    agents start staggered and form 0-2.5 s earlier than the virtual ones, which start
    together."""
    proc, virt = fault_baseline, fault_virtual_baseline
    assert checks.run_kind(proc) == "processes" and checks.run_kind(virt) == "virtual"

    def steady_rate(rec: runner.RunRecord) -> float:
        rates = []
        for i in range(1, rec.n + 1):
            ts = [t for t in rec.observer.accesses[i] if t >= 12.0]
            rates.append((len(ts) - 1) / (ts[-1] - ts[0]))
        return sum(rates) / len(rates)

    for rec in (proc, virt):
        t1 = rec.marks["stop"]
        err = analysis.window_errors(rec.series(), t1 - settings.TAIL_S, t1, rec.n, 0.9)
        assert err is not None, rec.name
        assert err[0] < 0.5 * settings.TOL * rec.cfg.fleet.d_star, rec.name
        assert err[1] < 0.5 * settings.TOL * TWO_PI / rec.n, rec.name
    assert steady_rate(proc) == pytest.approx(steady_rate(virt), rel=0.10)


@pytest.mark.integration
def test_bad_config(fault_out, fault_table):
    row = configs.bad_config(settings.SEED, fault_out)
    assert [c.name for c in row.checks] == [case for case, _, _ in configs.BAD_CONFIGS]
    judge_config(row, fault_table)


@pytest.mark.slow
@pytest.mark.fleet
@pytest.mark.integration
def test_missing_vehicle(fault_out, fault_table):
    row = configs.missing_vehicle(settings.SEED, fault_out)
    judge_config(row, fault_table)


def judge_config(
    row: FaultResult, table: list[FaultResult], known: Mapping[str, str] | None = None
) -> None:
    table.append(row)
    gaps = known or {}
    hard = [c for c in row.failed() if c.name not in gaps]
    assert not hard, "\n".join(f"{c.name}: {c.detail}" for c in hard)
    soft = [c for c in row.failed() if c.name in gaps]
    if soft:
        pytest.xfail("; ".join(f"known gap {c.name} ({gaps[c.name]}): {c.detail}" for c in soft))
