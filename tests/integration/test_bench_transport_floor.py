"""The transport floor of ``circumnav bench runtime``: the agents' access pattern (download a
row, then the acknowledged upload) against bare queryables, through the router and straight to
the server, in real processes on loopback."""

import pytest

from deploy.bench_runtime import transport_floor


@pytest.mark.parametrize("direct", [False, True], ids=["via-router", "straight"])
def test_the_floor_serves_the_access_pattern_and_reports_it(direct: bool) -> None:
    r = transport_floor(samples=40, clients=2, duration=0.5, direct=direct)
    assert r["direct"] is direct
    # every latency sample is a completed download + acknowledged upload (the client raises
    # on a missing reply), and the concurrent clients completed some too
    assert 0.0 < r["access_rtt_p50_ms"] <= r["access_rtt_p99_ms"]
    assert r["throughput_accesses_per_s"] > 0
    assert r["server_cpu_per_access_us"] > 0
