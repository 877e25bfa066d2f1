"""The fast path (``fastpath.enabled``): a fleet of 5 as real OS processes on loopback whose
poses (world -> agents) and velocity commands (agents -> radio) travel as UDP datagrams, the
rest on Zenoh, and the cloud accesses too.  The mission flies as on Zenoh, the hot path really
went by datagram, the tools that watch the run still see every vehicle at
``fastpath.watch_hz``, and after the mission a SIGKILL of the cloud: the restarted cloud
advertises a new port and the agents access it there."""

from __future__ import annotations

import os
import signal

import pytest

from agent.core.geometry import TWO_PI
from deploy.launch.up import Fleet
from tests.integration.conftest import fleet_config, fly_until_judged, formation_error

pytestmark = pytest.mark.integration
MISSION_S = 30.0
AFTER_RESTART_S = 5.0  # flown after the cloud's restart
N = 5
REFLOWN: list[str] = []  # why a flight was flown again (fly_until_judged)


@pytest.fixture(scope="module")
def fast_mission(tmp_path_factory):
    def config():  # fresh ports for every flight
        return fleet_config(
            N, fleet__kappa="1.0", fleet__alpha="0.5", vehicles__model="single_integrator",
            initial__radius_min="1.2", initial__radius_max="2.0", initial__seed="3",
            fastpath__enabled="true",
        )

    cfg = config()

    def fly(run_dir):
        cfg = config()
        with Fleet(cfg, run_dir, recording=False) as fleet:
            while fleet.mission_time() < MISSION_S:
                fleet.pump(0.5)
            os.killpg(fleet.sup.children["cloud"].pid, signal.SIGKILL)  # the mission judged
            fleet.pump(0.3)
            fleet.restart("cloud")  # the same SQLite file, a new UDP port
            restarted = fleet.mission_time()
            while fleet.mission_time() < restarted + AFTER_RESTART_S:
                fleet.pump(0.5)
            t_end = fleet.mission_time()
            codes = fleet.stop()
            metrics = fleet.metrics(codes)
            obs = fleet.observer
        return cfg, metrics["processes"], obs, codes, t_end, restarted

    def missed(made):
        dist, ang = formation_error(made[2], N, MISSION_S - 5.0, MISSION_S)
        return dist >= 0.10 * cfg.fleet.d_star or ang >= 0.10 * TWO_PI / N

    run_dir = tmp_path_factory.mktemp("fastpath") / "run"
    made, REFLOWN[:] = fly_until_judged(
        fly, missed, lambda m: m[1].get("world", {}).get("main", {}), run_dir)
    return made


def test_the_mission_flies_on_the_fast_path(fast_mission):
    cfg, _, obs, codes, _, _ = fast_mission
    assert all(code == 0 for code in codes.values()), codes
    # the tolerances of tests/integration/test_fleet_mission.py (10 % of D* and of 2π/N); a
    # flight that missed on a starved machine was flown again (REFLOWN says why)
    dist, ang = formation_error(obs, N, MISSION_S - 5.0, MISSION_S)
    assert dist < 0.10 * cfg.fleet.d_star, REFLOWN
    assert ang < 0.10 * TWO_PI / N, REFLOWN


def test_poses_and_commands_went_by_datagram(fast_mission):
    cfg, procs, _, _, t_end, _ = fast_mission
    world = procs["world"]["fast"]
    assert world["agents"] == N and world["send_errors"] == 0 and world["bad_addresses"] == 0
    taken = 0
    for i in range(1, N + 1):
        fast = procs[f"agent-{i}"]["fast"]
        shell = procs[f"agent-{i}"]["shell"]
        # every pose the agent used came as a datagram (it has no Zenoh pose subscription),
        # at the mocap's 100 Hz from before the start on
        assert fast["poses"] >= shell["poses"] >= 0.9 * cfg.rates.mocap_hz * t_end, (i, fast)
        assert fast["bad_datagrams"] == 0
        # only the commands sent before the radio's address came (at most a second's) went
        # on Zenoh
        assert fast["commands"] > 0.9 * (fast["commands"] + fast["commands_on_zenoh"]), fast
        assert fast["radio_address"] and fast["send_errors"] == 0
        taken += fast["poses"]
    # loopback does not lose datagrams: what the world sent, the agents read
    assert taken >= 0.99 * world["sent"], (taken, world["sent"])
    radio = procs["radio-radio0"]["values"]
    sent = sum(procs[f"agent-{i}"]["fast"]["commands"] for i in range(1, N + 1))
    assert radio["fast.commands"] >= 0.99 * sent, (radio["fast.commands"], sent)
    assert radio["latency.count"] > 0  # pose -> setpoint is measured as on Zenoh


def test_the_watchers_still_see_every_vehicle_at_the_watch_rate(fast_mission):
    """The observer (on Zenoh, like ``circumnav status`` and the recording) sees about
    ``fastpath.watch_hz`` poses a second of each vehicle, not the agents' 100."""
    cfg, _, obs, _, _, _ = fast_mission
    for i in range(1, N + 1):
        ts = [t for t, _, _ in obs.poses[i] if 5.0 <= t <= MISSION_S - 1.0]
        rate = len(ts) / (MISSION_S - 6.0)
        assert 0.8 * cfg.fastpath.watch_hz <= rate <= 1.2 * cfg.fastpath.watch_hz, (i, rate)


def test_the_cloud_accesses_went_by_datagram(fast_mission):
    """With ``fastpath.cloud`` (on with the fast path) every access after the cloud's first
    advertisement is two ``FastRequest`` datagrams answered on the agent's socket, and after
    the cloud's SIGKILL and restart the agents access it at its new port within a couple of
    seconds (the address is advertised at start; a request to the dead port times out and is
    retried by the shell's policy)."""
    _, procs, _, _, _, restarted = fast_mission
    for i in range(1, N + 1):
        agent = procs[f"agent-{i}"]
        fast, shell = agent["fast"], agent["shell"]
        assert shell["uploads"] >= 5 and fast["cloud_address"], (i, shell, fast)
        # at most the requests of the first second went on Zenoh (before the address came)
        assert fast["cloud_requests_on_zenoh"] <= 4, fast
        # a datagram per download and per upload, answered on loopback but for the requests
        # the dead cloud never saw
        requests = shell["downloads"] + shell["uploads"]
        assert fast["cloud_requests"] + fast["cloud_requests_on_zenoh"] >= requests, (fast, shell)
        assert fast["cloud_replies"] >= 0.9 * fast["cloud_requests"], fast
        after = [t for t in agent["access_times"] if t > restarted]
        assert len(after) >= 2 and after[0] - restarted < 2.5, (i, restarted, after)
    cloud = procs["cloud"]  # the restarted cloud's counters
    assert cloud["datagrams"] >= 2 * N and cloud["rows"] == N, cloud
    assert not any(k.startswith("rejected.") and v for k, v in cloud.items()), cloud
