"""The fleet floor of ``circumnav bench runtime``: real processes (a router, a mocap publisher,
bare echo agents, a sink) on loopback carry every pose to a command and report the chain."""

import psutil
import pytest

from deploy.bench.fleet_floor import describe, fleet_floor


def _ours() -> set[int]:
    """This process's descendants but multiprocessing's resource tracker (started with the
    first spawned process, it lives as long as this one)."""
    return {
        p.pid for p in psutil.Process().children(recursive=True)
        if "resource_tracker" not in " ".join(p.cmdline())
    }


@pytest.mark.parametrize("in_callback", [False, True])
def test_the_floor_carries_poses_to_commands_and_leaves_nothing_behind(in_callback: bool) -> None:
    before = _ours()
    r = fleet_floor(3, duration=1.0, hz=50.0, in_callback=in_callback)
    assert r["n"] == 3 and r["undecodable"] == 0 and r["in_callback"] is in_callback
    # 3 agents x 50 poses/s x 1 s: every pose answered by one command (a loaded machine may
    # coalesce a few: the echo answers only the newest waiting pose)
    assert 0.8 * r["commands_expected"] <= r["commands"] <= r["commands_expected"] + 3 * 2
    assert 0.0 < r["pose_to_command_p50_ms"] <= r["pose_to_command_p99_ms"]
    assert r["pose_to_command_max_ms"] < 1000.0  # no backlog: the chain keeps up at n = 3
    cores = r["cores"]
    # CPU times come in 10 ms clock ticks: over this 1 s a lightly loaded role may show none
    # (it did once in CI), so each role must be reported, the fleet's sum be positive
    assert all(cores[k] >= 0.0 for k in ("mocap", "router", "sink", "agents_total"))
    assert cores["all"] > 0.0
    assert cores["all"] >= cores["agents_total"] + cores["router"] - 1e-9
    assert "fleet floor N=3" in describe(r)
    assert ("Zenoh's callback" in describe(r)) is in_callback
    left = _ours() - before
    assert not left, f"processes left behind: {left}"


def test_the_udp_floor_carries_every_datagram_and_leaves_nothing_behind() -> None:
    from deploy.bench.udp_floor import udp_fleet_floor, wake_cost

    before = _ours()
    r = udp_fleet_floor(3, duration=1.0, hz=50.0)
    # 3 echoes x 50 datagrams/s x 1 s, each sent back at once (loopback UDP does not lose
    # datagrams this slow; the window's edges may cut one of each echo)
    assert r["commands_expected"] - 2 * 3 <= r["commands"] <= r["commands_expected"] + 3
    assert 0.0 < r["pose_to_command_p50_ms"] <= r["pose_to_command_p99_ms"] < 1000.0
    assert r["cores"]["all"] >= r["cores"]["echoes_total"] >= 0.0
    assert r["echo_cpu_per_pose_us"] == pytest.approx(r["cores"]["echo_mean"] / 50.0 * 1e6)
    w = wake_cost(duration=0.2)
    assert w["wakes"] > 20 and w["cpu_per_wake_us"] > 0.0
    left = _ours() - before
    assert not left, f"processes left behind: {left}"
