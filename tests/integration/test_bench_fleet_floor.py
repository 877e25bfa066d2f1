"""The fleet floor of ``circumnav bench runtime``: real processes (a router, a mocap publisher,
bare echo agents, a sink) on loopback carry every pose to a command and report the chain, with
Zenoh's latency controls as configured or express on Zenoh's pools (at Zenoh's defaults, the
floor is checked inside the quick bench of test_bench_fleet_run.py)."""

import psutil
import pytest

from deploy.base.config import QosSection
from deploy.bench.fleet_floor import describe, fleet_floor

pytestmark = pytest.mark.integration


def _ours() -> set[int]:
    """This process's descendants but multiprocessing's resource tracker (started with the
    first spawned process, it lives as long as this one)."""
    return {
        p.pid
        for p in psutil.Process().children(recursive=True)
        if "resource_tracker" not in " ".join(p.cmdline())
    }


@pytest.mark.parametrize(
    ("in_callback", "qos", "runtime"),
    [
        (False, QosSection(), "single"),
        (True, QosSection(), "single"),
        (False, QosSection(express=True), "pools"),
    ],
    ids=["loop", "callback", "loop-express-pools"],
)
def test_the_floor_carries_poses_to_commands_and_leaves_nothing_behind(
    in_callback: bool, qos: QosSection, runtime: str
) -> None:
    before = _ours()
    r = fleet_floor(3, duration=1.0, hz=50.0, in_callback=in_callback, qos=qos, runtime=runtime)
    assert r["n"] == 3 and r["undecodable"] == 0 and r["in_callback"] is in_callback
    assert r["zenoh_runtime"] == runtime
    assert r["qos"] == {
        "express": qos.express,
        "priority": qos.priority,
        "drop_poses": qos.drop_poses,
    }
    # 3 agents x 50 poses/s x 1 s: every pose answered by one command (a loaded machine may
    # coalesce a few: the echo answers only the newest waiting pose)
    assert 0.8 * r["commands_expected"] <= r["commands"] <= r["commands_expected"] + 3 * 2
    assert 0.0 < r["pose_to_command_p50_ms"] <= r["pose_to_command_p99_ms"]
    assert r["pose_to_command_max_ms"] < 1000.0  # no backlog: the chain keeps up at n = 3
    cores = r["cores"]
    # CPU times come in 10 ms clock ticks: over this 1 s a lightly loaded role may show none,
    # so each role must be reported, the fleet's sum be positive
    assert all(cores[k] >= 0.0 for k in ("mocap", "router", "sink", "agents_total"))
    assert cores["all"] > 0.0
    assert cores["all"] >= cores["agents_total"] + cores["router"] - 1e-9
    assert "fleet floor N=3" in describe(r)
    assert ("Zenoh's callback" in describe(r)) is in_callback
    assert f"express {'on' if qos.express else 'off'}" in describe(r)
    left = _ours() - before
    assert not left, f"processes left behind: {left}"
