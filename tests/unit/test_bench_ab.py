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


def test_each_side_of_the_ab_is_its_controls() -> None:
    """The sides as the fleet and its floor get them: ``zenoh.qos`` and ``zenoh.runtime``:
    the config's, Zenoh's defaults, express on Zenoh's pools, the config's on the pools."""
    from dataclasses import replace

    from deploy.base.config import load_config
    from deploy.bench.common import ZENOH_DEFAULTS

    configured = load_config(None).zenoh
    assert runtime._side("qos") == (configured.qos, configured.runtime)
    assert runtime._side("zenoh_default") == (ZENOH_DEFAULTS, configured.runtime)
    assert ZENOH_DEFAULTS.priority == "data" and not ZENOH_DEFAULTS.express
    assert runtime._side("express") == (replace(configured.qos, express=True), "pools")
    assert runtime._side("qos_pools") == (configured.qos, "pools")


SIDES = ("qos", "zenoh_default", "express")


def _points() -> list[dict]:
    """Two rounds of three sides: p99 [ms] 4, 6 (qos); 8, 10 (zenoh_default); 2, 2
    (express); cores 1 each but the express side's second round (3)."""
    p99 = {"qos": (4.0, 6.0), "zenoh_default": (8.0, 10.0), "express": (2.0, 2.0)}
    return [
        {
            "variant": v,
            "pair": k,
            "p50_ms": p99[v][k] / 2,
            "p99_ms": p99[v][k],
            "cores": 3.0 if (v, k) == ("express", 1) else 1.0,
        }
        for k in range(2)
        for v in SIDES
    ]


def test_the_ab_takes_medians_per_side_and_ratios_over_the_first() -> None:
    ab = runtime.compare(5, _points(), SIDES)
    assert ab["n"] == 5 and ab["target_p99_ms"] == runtime.TARGET_P99_MS[5]
    assert ab["qos"] == {"p50_ms": 2.5, "p99_ms": 5.0, "cores": 1.0}
    assert ab["zenoh_default"]["p99_ms"] == 9.0 and ab["express"]["cores"] == 2.0
    ratios = ab["ratio_over_qos"]
    assert set(ratios) == {"zenoh_default", "express"}
    assert ratios["zenoh_default"]["p99_ms"] == pytest.approx(9.0 / 5.0)
    assert ratios["express"] == pytest.approx({"p50_ms": 0.4, "p99_ms": 0.4, "cores": 2.0})
    # a side whose every round failed has no figures and no ratio, the others keep theirs
    failed = [p if p["variant"] != "express" else {**p, "p99_ms": None} for p in _points()]
    ab = runtime.compare(5, failed, SIDES)
    assert ab["express"]["p99_ms"] is None and ab["ratio_over_qos"]["express"]["p99_ms"] is None
    assert ab["ratio_over_qos"]["zenoh_default"]["p99_ms"] == pytest.approx(1.8)


def test_the_table_has_a_row_per_chain_and_side() -> None:
    ab = runtime.compare(5, _points(), SIDES)
    res = {"plan": {"variants": list(SIDES)}, "fleet_floor_ab": [ab], "qos_ab": [ab]}
    lines = runtime.table(res).splitlines()
    assert lines[0] == "pose -> setpoint [ms] on each side of the A/B (medians over the rounds)"
    rows = [line.split() for line in lines[3:]]
    assert [r[:3] for r in rows] == [
        ["5", chain, side] for chain in ("fleet", "floor") for side in SIDES
    ]
    by_side = {r[2]: r for r in rows[:3]}
    assert by_side["qos"][-1] == "1.00" and by_side["zenoh_default"][-1] == "1.80"
    assert by_side["express"][3:5] == ["1.00", "2.00"]  # p50, p99 [ms]


def test_the_command_line_sets_the_plan(monkeypatch, tmp_path) -> None:
    """``circumnav bench runtime --quick`` with sizes, flight and sides given: the plan the
    bench runs (nothing flown here)."""
    from deploy.cli import main

    plans = []
    monkeypatch.setattr(runtime, "main", lambda out, plan: plans.append((out, plan)))
    out = tmp_path / "b.json"
    args = ["bench", "runtime", "--quick", "--sizes", "2,4", "--duration", "4"]
    assert main([*args, "--sides", ",".join(SIDES), "--out", str(out)]) == 0
    ((got_out, plan),) = plans
    assert got_out == out and plan.sizes == (2, 4) and plan.duration == 4.0
    assert plan.variants == SIDES and plan.pairs == 1 and plan.extras is False
    assert plan.floor_s == 2.0 and plan.links == (True,)  # the quick plan's
    assert main(["bench", "runtime", "--out", str(out)]) == 0
    assert plans[1][1] == runtime.Plan()
