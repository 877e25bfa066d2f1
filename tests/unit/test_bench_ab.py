"""The runtime bench's A/B loop: a flight that fails is a point with its error, not the end."""

from __future__ import annotations

import pytest

from deploy.bench import runtime
from deploy.launch.supervise import ChildNotReady


def point(r: dict) -> dict:
    return {"p50_ms": r["p50"], "p99_ms": r["p99"], "cores": 1.0}


def test_a_failed_flight_is_recorded_and_the_other_rounds_count() -> None:
    def run(side: str, k: int) -> dict:
        if side == "b" and k == 0:
            raise ChildNotReady("agent-24 exited with code 1 before it was ready\nlog tail")
        return {"p50": 1.0, "p99": 4.0 if side == "a" else 2.0}

    ab, first = runtime._ab(50, 2, ("a", "b"), run, point)
    failed = [p for p in ab["runs"] if "error" in p]
    assert failed == [
        {
            "variant": "b",
            "pair": 0,
            "error": "agent-24 exited with code 1 before it was ready",
            "p50_ms": None,
            "p99_ms": None,
            "cores": None,
        }
    ]
    assert ab["b"]["p99_ms"] == 2.0  # the round that flew
    assert ab["ratio_over_a"]["b"]["p99_ms"] == pytest.approx(0.5)
    assert first["p99"] == 4.0


def test_when_every_flight_fails_the_bench_says_why() -> None:
    def run(side: str, k: int) -> dict:
        raise ChildNotReady("router did not start")

    with pytest.raises(ChildNotReady, match="router did not start"):
        runtime._ab(5, 1, ("a",), run, point)
