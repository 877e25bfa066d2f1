"""The virtual-clock fleet (deploy/faults/virtual.py) is faithful: without a fault it flies the
paper's mission with the paper's access rate, a run is a function of (config, seed), and each
injected fault really reaches the agents through the same link models the processes use."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from agent.core.geometry import TWO_PI
from deploy.faults import checks, runner, settings, suite, vehicles, virtual
from deploy.faults.cloud_agents import CLOUD_BURST, CLOUD_LOSS, cloud_link
from deploy.faults.vehicles import MOCAP, MOCAP_GAPS, RADIO_LOSS

SEED = settings.SEED


@pytest.fixture(scope="module")
def out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("virtual")


@pytest.fixture(scope="module")
def base(fault_virtual_flight: runner.RunRecord) -> runner.RunRecord:
    """The fault-free virtual flight of seed SEED, the one the suite's virtual scenarios
    compare with (conftest.py)."""
    return fault_virtual_flight


def test_the_heap_breaks_ties_in_the_order_events_were_scheduled():
    heap = virtual.EventHeap(0.0)
    seen: list[str] = []
    for name in "cab":
        heap.at(1.0, seen.append, name)
    heap.at(0.5, seen.append, "first")
    heap.at(2.0, seen.append, "later")
    heap.run_until(1.0)
    assert seen == ["first", "c", "a", "b"] and heap.now == 1.0
    heap.at(0.2, seen.append, "past")  # never before now
    heap.run_until(3.0)
    assert seen[4:] == ["past", "later"]


def test_the_fault_free_fleet_forms_the_circle(base):
    """Single integrators stepped at 200 Hz, poses at 100 Hz: after 20 s every distance is
    within 2 % of D* and every angle within 2 % of 2π/N over the last 2 s (sampled every
    50 ms from the mocap poses)."""
    t1 = base.marks["stop"]
    tail = [(d, b) for t, d, b in base.series() if t >= t1 - 2.0]
    assert len(tail) >= 39
    n, d_star = base.n, base.cfg.fleet.d_star
    dist = max(abs(x) for d, _ in tail for x in d)
    angle = max(abs(x - TWO_PI / n) for _, b in tail for x in b)
    assert dist < 0.02 * d_star
    assert angle < 0.02 * TWO_PI / n


def test_the_steady_access_rate_is_rule_b_prediction(base):
    """Under Rule B each agent accesses κ(α + 2π/N)/(2π/N) times a second once formed: its
    mean interval between accesses over the formed part (t >= 12 s) matches within 5 %."""
    cfg = base.cfg.fleet
    assert cfg.rule == "B"
    slot = TWO_PI / base.n
    predicted = cfg.kappa * (cfg.alpha + slot) / slot
    for i in range(1, base.n + 1):
        ts = [t for t in base.observer.accesses[i] if t >= 12.0]
        assert len(ts) >= 10
        rate = (len(ts) - 1) / (ts[-1] - ts[0])
        assert rate == pytest.approx(predicted, rel=0.05), i


def test_a_run_is_a_function_of_config_and_seed(base, out):
    again = virtual.run_virtual("again", runner.fault_config(SEED), out)
    assert again.series() == base.series()
    assert again.observer.accesses == base.observer.accesses
    assert again.rows == base.rows
    other = virtual.run_virtual("other", runner.fault_config(SEED + 1), out, mission_s=5.0)
    assert other.observer.poses[1][0] != base.observer.poses[1][0]  # another start


def test_cloud_loss_reaches_the_agents(base, out):
    """20 % loss each way: the agents' own link models drop about a fifth of their messages,
    and their shells time out and retry (the baseline's never do)."""
    rec = virtual.run_virtual(
        "loss", runner.fault_config(SEED, cloud_link(CLOUD_LOSS)), out, mission_s=15.0
    )
    for i in range(1, rec.n + 1):
        m, b = rec.agent_metrics(i), base.agent_metrics(i)
        legs = m["link_cloud"].values()
        sent = sum(leg["sent"] for leg in legs)
        lost = sum(leg["dropped_loss"] for leg in legs)
        assert 0.12 < lost / sent < 0.28, i  # 20 %, binomial over ~400 messages
        assert m["shell"]["download_timeouts"] + m["shell"]["upload_retries"] > 0, i
        assert b["shell"]["download_timeouts"] == b["shell"]["upload_retries"] == 0
        assert "link_cloud" not in b
    assert checks.timeouts(rec) > 0 and checks.timeouts(base) == 0


def test_cloud_bursts_reach_the_agents(out):
    rec = virtual.run_virtual(
        "burst", runner.fault_config(SEED, cloud_link(CLOUD_BURST)), out, mission_s=15.0
    )
    tot = checks.link_totals(rec, "cloud")
    assert tot["dropped_burst"] > 0.1 * tot["sent"] and tot["dropped_loss"] == 0


def test_mocap_gaps_and_drops_reach_the_agents(base, out):
    """Every pose captured in a gap is lost: each agent's poses have a hole of >= 0.4 s in
    each gap; elsewhere about 30 % of the frames are dropped; the noise shows in the pose
    noise each agent learns."""
    rec = virtual.run_virtual("mocap", runner.fault_config(SEED, MOCAP), out, mission_s=14.0)
    frames = rec.processes["world"]["main"]["mocap.frames"]
    for i in range(1, rec.n + 1):
        taken = rec.probe.taken[i]
        for g0, g1 in MOCAP_GAPS:
            around = [t for t in taken if g0 - 0.5 <= t <= g1 + 0.5]
            hole = max(b - a for a, b in itertools.pairwise(around))
            assert hole >= g1 - g0 - 1e-9, (i, g0)
            assert not any(g0 <= t < g1 for t in taken)
        share = len(taken) / frames
        assert 0.6 < share < 0.75, i  # 70 % kept, minus the gaps' 1.6 s of 14.5 s
        # the baseline's agents take every frame (the last one is on its way at the stop)
        assert len(base.probe.taken[i]) >= base.processes["world"]["main"]["mocap.frames"] - 1
        assert rec.agent_metrics(i)["pose_noise_std_m"] > 0.005
    assert base.agent_metrics(1)["pose_noise_std_m"] < 0.001


def test_radio_loss_reaches_the_vehicles(base, out):
    """30 % of the setpoints from the radio are lost and the rest arrive 0.1 s late."""
    rec = virtual.run_virtual("radio", runner.fault_config(SEED, RADIO_LOSS), out, mission_s=10.0)
    sent = rec.processes["radio-radio0"]["values"]["linkmodel.mavlink_out.sent"]
    got = sum(v["setpoints"] for v in rec.processes["world"]["vehicles"].values())
    assert got / sent == pytest.approx(0.7, abs=0.03)
    fleet = rec.extras["fleet"]
    delays = [
        m.counters.total_delay_s / m.counters.delivered for m in fleet.radio.mavlink_links.values()
    ]
    assert delays == pytest.approx([0.1] * rec.n)
    base_got = sum(v["setpoints"] for v in base.processes["world"]["vehicles"].values())
    assert base_got == base.processes["radio-radio0"]["values"]["linkmodel.mavlink_out.sent"]


def test_clock_offsets_reach_the_agents_and_sync_removes_them(out):
    """Agents 2 and 4 run 60 ms ahead and 40 ms behind: their telemetry stamps say so (the
    least-delayed message, one hop late); with clock.sync they read the world's clock."""
    skew = virtual.run_virtual(
        "skew",
        runner.fault_config(SEED, {"clock.sync": "false"}),
        out,
        mission_s=5.0,
        offsets=vehicles.OFFSETS,
    )
    seen = vehicles.offsets_of(skew)
    for i in range(1, skew.n + 1):
        want = vehicles.OFFSETS.get(i, 0.0) - virtual.HOP_S
        assert seen[i] == pytest.approx(want, abs=1e-9), i
    synced = virtual.run_virtual(
        "synced", runner.fault_config(SEED), out, mission_s=5.0, offsets=vehicles.OFFSETS
    )
    seen = vehicles.offsets_of(synced)
    assert all(abs(v + virtual.HOP_S) < 1e-9 for v in seen.values())
    assert all(synced.agent_metrics(i)["clock"]["synced"] for i in range(1, synced.n + 1))
    assert math.isclose(synced.agent_metrics(2)["clock"]["offset_s"], -0.06, abs_tol=1e-9)


def test_a_virtual_run_leaves_the_files_of_a_process_run(base):
    for name in ("poses.csv", "events.csv", "telemetry.csv", "marks.json"):
        assert (base.run_dir / name).stat().st_size > 0, name
    ts = np.array([t for t, _, _ in base.observer.poses[1]])
    assert np.all(np.diff(ts) > 0)


def test_circumnav_faults_flies_the_virtual_scenarios_without_processes(tmp_path):
    """``circumnav faults --only mocap``: the virtual baseline and the scenario, nothing else;
    the table and faults.json say how each row flew."""
    import json

    assert suite.main(tmp_path, only=["mocap"]) == 0
    rows = json.loads((tmp_path / "faults.json").read_text())
    assert [(r["fault"], r["run"], r["outcome"]) for r in rows] == [
        ("baseline", "virtual", "pass"),
        ("mocap", "virtual", "pass"),
    ]
    assert "| mocap | virtual |" in (tmp_path / "faults.md").read_text()
    assert not (tmp_path / "baseline").exists()  # no process flight was made
