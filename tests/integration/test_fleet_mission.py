"""The whole fleet as real OS processes on loopback: the mission, the access rate Rule B
predicts, one process per agent, nothing left behind; and agreement with the simulator."""

from __future__ import annotations

import os

import numpy as np
import psutil
import pytest

from agent.core.geometry import TWO_PI
from deploy.base.config import initial_positions
from deploy.base.session import control_params
from deploy.launch.status import collect, format_status
from deploy.launch.up import Fleet
from tests.integration.conftest import fleet_config, fly_until_judged, formation_error, thread_names
from world.sim.metrics import winding_number
from world.sim.reference import simulate
from world.sim.scenario import Scenario

pytestmark = [pytest.mark.integration, pytest.mark.fleet]
MISSION_S = 30.0
"""The flight [mission s]: the exact simulator of this start (seed 3) has the angles within
10 % of 2π/N from 5.9 s, 3 % from 10.0 s and 1 % from 13.6 s, so the last 5 s (formation) and
the last 15 s (access rate) lie well inside the steady state, and the simulator comparison
(from 2 s) spends most of its samples there too."""
THREADS: dict[str, list[str]] = {}  # thread names of each process, read in flight
REFLOWN: list[str] = []  # why a flight was flown again (fly_until_judged)


@pytest.fixture(scope="module")
def mission(tmp_path_factory):
    def config():  # fresh ports for every flight
        return fleet_config(
            5,
            fleet__kappa="1.0",
            fleet__alpha="0.5",
            vehicles__model="single_integrator",
            initial__radius_min="1.2",
            initial__radius_max="2.0",
            initial__seed="3",
        )

    cfg = config()

    def fly(run_dir):
        cfg = config()
        with Fleet(cfg, run_dir, recording=True) as fleet:
            pids = {name: c.pid for name, c in fleet.sup.children.items()}
            while fleet.mission_time() < MISSION_S:
                fleet.pump(0.5)
                fleet.sample_usage()
                if not THREADS and fleet.mission_time() > 5.0:
                    THREADS.update({name: thread_names(pid) for name, pid in pids.items()})
            live = collect(cfg, timeout=3.0, secrets=fleet.secrets)
            codes = fleet.stop()
            metrics = fleet.write_results(codes)
            obs = fleet.observer
        return cfg, run_dir, pids, codes, metrics, obs, live

    def missed(made):
        dist, ang = formation_error(made[5], 5, MISSION_S - 5.0)
        return dist >= 0.10 * cfg.fleet.d_star or ang >= 0.10 * TWO_PI / 5

    run_dir = tmp_path_factory.mktemp("mission") / "run"
    made, REFLOWN[:] = fly_until_judged(
        fly,
        missed,
        lambda m: m[4]["processes"].get("world", {}).get("main", {}),
        run_dir,
        lambda m: m[4]["ready_at_s"],
    )
    return made


def test_formation_distance_and_angles(mission):
    cfg, _, _, _, _m, obs, _ = mission
    # tolerances: the vehicles track (8b) through mocap poses ~10 ms old (dead-reckoned) and
    # commands held for 20 ms; scheduling stalls of 100-300 ms on a shared 2-core machine (9
    # processes) let a vehicle run on a stale command, ~1.8 m/s × 0.1 s × sin(ω·0.1 s) ≈ 3 cm
    # off its arc per stall, which (9a) folds into x̂ at the next measurement: 10 % of D* and
    # of 2π/N (a quiet machine stays within 2-3 %).
    # a flight that missed on a starved machine was flown again (REFLOWN says why)
    tail = [s for s in obs.series() if s[0] > MISSION_S - 5.0]
    assert tail, "no poses in the last 5 s"
    dist, ang = formation_error(obs, 5, MISSION_S - 5.0)
    winding = winding_number(tail[-1][2])  # 2: the star polygon
    assert dist < 0.10 * cfg.fleet.d_star, REFLOWN
    assert ang < 0.10 * TWO_PI / 5, f"gaps at the end {tail[-1][2]}, winding {winding}; {REFLOWN}"


def test_access_rate_is_rule_b_steady_state(mission):
    cfg, _, _, _, _m, obs, _ = mission
    f = cfg.fleet
    predicted = f.kappa * (f.alpha + TWO_PI / f.n) / (TWO_PI / f.n)  # accesses/s per agent
    rates = obs.access_rates(MISSION_S - 15.0, MISSION_S)
    for i, r in rates.items():
        # 15 s window ≈ 21 accesses: ±1 access is ±5 %; the angles are within 6 % of 2π/N
        assert r == pytest.approx(predicted, rel=0.12), f"agent {i}"


def test_every_agent_is_its_own_os_process_and_nothing_is_left(mission):
    cfg, run_dir, pids, codes, m, _, _ = mission
    agent_pids = [pids[f"agent-{i}"] for i in range(1, cfg.fleet.n + 1)]
    assert len(set(agent_pids)) == cfg.fleet.n
    assert all(code == 0 for code in codes.values()), codes
    for name, pid in pids.items():
        assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE, (
            name
        )
    for i in range(1, cfg.fleet.n + 1):
        assert m["processes"][f"agent-{i}"]["agent"] == i
    assert (run_dir / "summary.png").read_bytes()[:4] == b"\x89PNG"
    assert (run_dir / "metrics.json").exists() and (run_dir / "config.toml").exists()
    assert (run_dir / "recording.rrd").stat().st_size > 1000


def test_every_process_runs_zenoh_on_one_thread(mission):
    # zenoh.runtime = "single" (the default): Zenoh's runtimes handed over to one "app"
    # worker; Zenoh's own pools would show rx-0, rx-1, tx-0, acc-0 and net-0 threads too
    assert set(THREADS) == set(mission[2])
    for name, threads in THREADS.items():
        zenoh_threads = sorted(
            t for t in threads if t.split("-")[0] in ("app", "acc", "tx", "rx", "net")
        )
        assert zenoh_threads and all(t.startswith("app-") for t in zenoh_threads), (name, threads)


def test_the_relays_run_under_sched_fifo_and_the_agents_do_not(mission):
    # sched.fifo_priority = 10 (the default): the world and the radio ask for SCHED_FIFO,
    # which root (this test's machine, CI's) is granted; the agents never ask
    cfg, _, _, _, m, _, _ = mission
    expected = "fifo" if os.geteuid() == 0 else "other"
    assert m["processes"]["world"]["sched"] == expected
    assert m["processes"]["radio-radio0"]["sched"] == expected
    assert all("sched" not in m["processes"][f"agent-{i}"] for i in range(1, cfg.fleet.n + 1))


def test_every_agent_reads_the_worlds_clock(mission):
    cfg, _, _, _, m, _, _ = mission
    for i in range(1, cfg.fleet.n + 1):
        clock = m["processes"][f"agent-{i}"]["clock"]
        # one host, no skew: the offset found is within its own bound (half the fastest
        # loopback round trip, well under a millisecond)
        assert clock["synced"] and clock["samples"] == cfg.clock.samples
        assert abs(clock["offset_s"]) <= clock["error_bound_s"] + 1e-4 < 2e-3


def test_simulator_and_distributed_run_agree(mission):
    """Same core, same start: β_i(t) of the processes follows the exact simulator's."""
    cfg, _, _, _, _, obs, _ = mission
    scn = Scenario(
        control_params(cfg), (cfg.target.x, cfg.target.y), initial_positions(cfg), horizon=MISSION_S
    )
    sim = simulate(scn, 0, trace=True).trace
    ts = np.array(sim.t)
    errs = []
    for t, _, beta in obs.series():
        if 2.0 <= t <= MISSION_S - 1:
            k = min(np.searchsorted(ts, t), len(ts) - 1)
            errs.append(max(abs(a - b) for a, b in zip(beta, sim.beta[k])))
    # both runs converge to 2π/N; in the transient the processes lag the simulator by their
    # pose-to-command latency (~10-30 ms at ω ≈ 1.8 rad/s: a few 0.01 rad per access)
    assert np.median(errs) < 0.1
    assert errs[-1] < 0.08


def test_status_shows_table_i_and_live_processes(mission):
    cfg, *_, live = mission
    rows = live["rows"]
    assert sorted(rows) == [1, 2, 3, 4, 5] and all(r is not None for r in rows.values())
    for i, r in rows.items():
        assert r.agent == i and r.tau_next > r.tau > 0 and r.omega > 0
    for name in ("cloud/main", "world/main", "radio/radio0", *(f"agent/{i}" for i in range(1, 6))):
        assert name in live["alive"], live["alive"]
    text = format_status(cfg, live)
    assert "Table I" in text and "agent/3" in text
