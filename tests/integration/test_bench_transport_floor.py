"""``circumnav bench runtime``'s access measurements in real processes on loopback: the agents'
access pattern (download a row, then the acknowledged upload) on the access channel, through the
router (over the cloud's direct link both are checked inside the quick bench of
test_bench_fleet_run.py), against the real cloud and against the bare server of the transport
floor; and the capacity load of two load processes."""

import pytest

from deploy.bench.access import isolation, transport_floor

pytestmark = pytest.mark.integration


def test_the_floor_serves_the_access_pattern_through_the_router() -> None:
    r = transport_floor(samples=40, clients=2, duration=0.5, direct=False)
    assert r["direct"] is False
    # every latency sample is a completed download + acknowledged upload (the client raises
    # on a missing reply or one that answers another request), and the concurrent clients
    # completed some too
    assert 0.0 < r["access_rtt_p50_ms"] <= r["access_rtt_p99_ms"]
    assert r["throughput_accesses_per_s"] > 0
    assert r["server_cpu_per_access_us"] > 0


def test_the_cloud_serves_the_access_channel_through_the_router() -> None:
    r = isolation(samples=40, clients=2, duration=0.5, direct=False)
    assert r["direct_link"] is False
    assert r["samples"] == 40  # each one a row read and an acknowledged upload
    assert 0.0 < r["access_rtt_p50_ms"] <= r["access_rtt_p99_ms"]
    assert r["throughput_accesses_per_s"] > 0 and r["cloud_cpu_per_access_us"] > 0


def test_the_capacity_load_completes_checked_accesses_against_the_cloud() -> None:
    from deploy.bench.capacity import capacity

    r = capacity(clients=2, per_client=3, warmup=0.2, duration=0.5)
    # every reply was the right kind (a row or NoRow, then an accepted WriteAck) and none
    # went missing; the six played agents completed accesses inside the window
    assert r["error_count"] == 0, r["errors"]
    assert r["agents_in_flight"] == 6 and r["accesses"] > 6
    assert r["accesses_completed_in_all"] >= r["accesses"]
    assert 0.0 < r["access_rtt_p50_ms"] <= r["access_rtt_p99_ms"]
    assert r["cloud_cpu_per_access_us"] > 0 and r["cpu_pct"]["cloud"] > 0
