"""``circumnav bench runtime``: latency and throughput of the distributed runtime on Zenoh.

The machine's wake-up floor; the cloud in isolation (:mod:`deploy.bench.access`), its capacity
(:mod:`deploy.bench.capacity`) and the transport floor; per fleet size, the fleet's floor
(:mod:`deploy.bench.fleet_floor`) and the fleet itself on each side of the A/B
(:data:`VARIANTS`, alternated in each round); unless ``quick``, the extras.  docs/RUNTIME.md
describes each figure.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import Any, Final

from deploy.base.config import QosSection, load_config
from deploy.base.ports import loopback_overrides
from deploy.bench.access import isolation, transport_floor
from deploy.bench.capacity import SHAPES, sweep
from deploy.bench.common import (
    FIGURES,
    ZENOH_DEFAULTS,
    cores,
    machine_floor,
    medians,
    ms,
    quantiles_ms,
)
from deploy.bench.fleet_floor import describe, fleet_floor
from deploy.launch.supervise import ChildNotReady

TARGET_P99_MS: Final = {5: 5.0, 20: 10.0, 50: 26.0}
"""Pose -> setpoint p99 targets [ms] by fleet size."""

VARIANTS: Final[dict[str, dict[str, str]]] = {
    "qos": {},
    "zenoh_default": {f"zenoh.qos.{k}": str(v).lower() for k, v in asdict(ZENOH_DEFAULTS).items()},
    "express": {"zenoh.qos.express": "true", "zenoh.runtime": "pools"},
    "qos_pools": {"zenoh.runtime": "pools"},
    "insecure": {"zenoh.auth.enabled": "false"},
}
"""The sides of the A/B as config overrides: ``zenoh.qos`` as configured, Zenoh's defaults,
express on (it needs ``zenoh.runtime = "pools"``), as configured on those pools, and without
the default authentication and access control (the fleet floor has none on any side)."""


@dataclass(frozen=True, slots=True)
class Plan:
    """What one run of the bench measures, and for how long [s]."""

    sizes: tuple[int, ...] = (5, 20, 50)
    duration: float = 20.0  # flight of every fleet run
    access_duration: float = 90.0  # the smallest fleet's flight, for its pooled access p99
    pairs: int = 2  # A/B rounds per fleet size
    variants: tuple[str, ...] = ("qos", "zenoh_default", "express")  # the reference first
    floor_s: float = 10.0  # recording window of every fleet floor
    machine_s: float = 10.0  # the idle machine floor
    samples: int = 3000  # latency samples of the isolated access round trip
    links: tuple[bool, ...] = (True, False)  # the cloud's direct link, the router
    clients: int = 4  # concurrent clients of the isolation and the transport floor
    access_s: float = 3.0  # their throughput window
    shapes: tuple[tuple[int, int], ...] = SHAPES  # capacity's (load processes, agents each)
    capacity_s: tuple[float, float] = (1.0, 3.0)  # capacity's warm-up and window
    extras: bool = True  # section 4

    @classmethod
    def quick(cls) -> Plan:
        """Every section once, small and short: an end-to-end check, not a measurement."""
        short = dict(floor_s=2.0, machine_s=1.0, access_s=0.5, samples=100)
        small = dict(links=(True,), clients=2, shapes=((1, 4),), capacity_s=(0.2, 0.5))
        return cls((3,), 3.0, 0.0, 1, ("qos", "zenoh_default"), extras=False, **short, **small)

    def flight(self, n: int) -> float:
        return max(self.duration, self.access_duration) if n == min(self.sizes) else self.duration


def _floor_proc(duration: float, out: Any) -> None:
    out.put(machine_floor(duration))


def fleet_run(
    n: int,
    duration: float,
    out_dir: Path,
    extra: dict[str, str] | None = None,
    recording: bool = False,
) -> dict[str, Any]:
    """A fleet of ``n`` flying ``duration`` s on loopback in ``out_dir/fleet<n>`` (``extra``:
    more overrides; ``recording``: the rerun recording on, as ``circumnav up`` has it)."""
    from deploy.launch.up import Fleet

    overrides = {
        **loopback_overrides(n, f"bench{n}"),
        **(extra or {}),
        "fleet.kappa": "1.0",
        "fleet.alpha": "0.5",
        "initial.radius_min": "1.0",
        "initial.radius_max": "1.5",
    }
    cfg = load_config(None, overrides)
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    with Fleet(cfg, out_dir / f"fleet{n}", recording=recording) as fleet:
        # the machine's own wake-up floor while the fleet flies (one more sleeping process)
        probe = ctx.Process(target=_floor_proc, args=(duration, q), daemon=True)
        probe.start()
        start = time.monotonic()
        _pump_until(fleet, start + min(5.0, duration / 4))  # the steady flight, not start-up
        cpu0, t0 = _cpu_s(fleet.usage), time.monotonic()
        _pump_until(fleet, start + duration)
        cpu1, window = _cpu_s(fleet.usage), max(time.monotonic() - t0, 1e-9)
        floor = q.get(timeout=60)
        probe.join(10)
        codes = fleet.stop()
        m = fleet.metrics(codes)
    return {
        "n": n,
        "duration_s": duration,
        "qos": asdict(cfg.zenoh.qos),
        "zenoh_runtime": cfg.zenoh.runtime,
        **_fleet_figures(m),
        "machine_floor": floor,
        "flight_cores": cores(cpu0, cpu1, window),
        "exit_codes_nonzero": {k: v for k, v in codes.items() if v not in (0, None)},
    }


def _pump_until(fleet: Any, until: float) -> None:
    while (left := until - time.monotonic()) > 0:
        fleet.pump(min(1.0, left))
        fleet.sample_usage()


def _fleet_figures(m: dict[str, Any]) -> dict[str, Any]:
    """The access round trips, the radio's latency and the resources of a fleet's metrics."""
    rtt50, rtt99, pooled, lat, early = [], [], [], {}, {}
    for name, pm in m["processes"].items():
        if name.startswith("agent-"):
            rtt50.append(pm.get("access_rtt_p50_s", math.nan))
            rtt99.append(pm.get("access_rtt_p99_s", math.nan))
            pooled += [r for r in pm.get("access_rtts_s", []) if r is not None]
        if name.startswith("radio"):
            lat = pm.get("latency", {})  # from the start (t = 0)
            early = pm.get("latency_before_start", {})
    usage = m["resources"]
    agents = [u for k, u in usage.items() if k.startswith("agent-")]
    others = {k: u for k, u in usage.items() if not k.startswith("agent-")}
    return {
        "access_rtt_p50_ms_median_over_agents": 1e3 * statistics.median(rtt50) if rtt50 else None,
        "access_rtt_p99_ms_worst_agent": 1e3 * max(rtt99) if rtt99 else None,
        # every access of the fleet pooled: over a short flight one agent's p99 is its slowest
        "access_rtt_fleet_ms": quantiles_ms(pooled),
        "pose_to_setpoint": lat,
        "pose_to_setpoint_before_start": early,
        "cpu_s": {k: u["cpu_s"] for k, u in others.items()},
        "agent_cpu_s_mean": statistics.mean(u["cpu_s"] for u in agents) if agents else None,
        "agent_rss_mb_mean": (
            statistics.mean(u["rss_max_bytes"] for u in agents) / 2**20 if agents else None
        ),
        "rss_mb": {k: u["rss_max_bytes"] / 2**20 for k, u in others.items()},
    }


def _cpu_s(usage: dict[str, dict[str, Any]]) -> dict[str, float]:
    """CPU time [s] of every process as of the fleet's last ``sample_usage``."""
    return {name: u["cpu_s"] for name, u in usage.items()}


def _point(p50: Any, p99: Any, samples: int, c: dict[str, float], **more: Any) -> dict[str, Any]:
    """One A/B sample: p50 / p99 [ms], their sample count, cores (all, agents) and ``more``."""
    sample = {"p50_ms": p50, "p99_ms": p99, "samples": samples, "cores": c["all"]}
    return {**sample, "agent_cores": c["agents_total"], **more}


def _fleet_point(r: dict[str, Any]) -> dict[str, Any]:
    """A fleet run as one A/B sample: pose -> setpoint."""
    lat, codes = r["pose_to_setpoint"], r["exit_codes_nonzero"]
    p50, p99 = ms(lat, "run_p50_s"), ms(lat, "run_p99_s")
    return _point(p50, p99, lat.get("count", 0), r["flight_cores"], exit_codes_nonzero=codes)


def _floor_point(r: dict[str, Any]) -> dict[str, Any]:
    """A fleet floor as one A/B sample: pose -> command."""
    p50, p99 = r["pose_to_command_p50_ms"], r["pose_to_command_p99_ms"]
    return _point(p50, p99, r["commands"], r["cores"])


def compare(n: int, points: list[dict[str, Any]], variants: tuple[str, ...]) -> dict[str, Any]:
    """The A/B of one fleet size: per side the medians over the rounds, and each other side's
    ratio to the first (``ratio_over_<first>``; > 1: the first is faster or cheaper)."""
    out: dict[str, Any] = {"n": n, "target_p99_ms": TARGET_P99_MS.get(n), "runs": points}
    for v in variants:
        out[v] = medians([p for p in points if p["variant"] == v])
    a = out[variants[0]]
    out[f"ratio_over_{variants[0]}"] = {
        v: {k: None if not a[k] or out[v][k] is None else out[v][k] / a[k] for k in a}
        for v in variants[1:]
    }
    return out


def _side(variant: str) -> tuple[QosSection, str]:
    """The ``zenoh.qos`` and ``zenoh.runtime`` of a side of the A/B."""
    z = load_config(None, VARIANTS[variant]).zenoh
    return z.qos, z.runtime


Run = Callable[[str, int], dict[str, Any]]


def _ab(
    n: int, pairs: int, variants: tuple[str, ...], run: Run, point: Callable[..., dict[str, Any]]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """``run(side, round)`` on each side, alternated ``pairs`` times: (the A/B, the first run).
    A flight that fails (a process that did not start, on an overloaded machine) is a point
    with its ``error`` and no figures; the bench goes on, unless every flight failed."""
    points, runs = [], []
    failure: Exception | None = None
    for k in range(pairs):
        for v in variants:
            try:
                runs.append(run(v, k))
            except (ChildNotReady, RuntimeError, TimeoutError) as exc:
                failure = exc
                first_line = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                print(f"N={n} ({v}, round {k + 1}): failed: {first_line}", flush=True)
                figures = dict.fromkeys(FIGURES)
                points.append({"variant": v, "pair": k, "error": first_line, **figures})
                continue
            points.append({"variant": v, "pair": k, **point(runs[-1])})
    if not runs and failure is not None:
        raise failure
    return compare(n, points, variants), runs[0]


def _latency_ms(lat: dict[str, Any]) -> str:
    """A radio's latency summary [s] as one line [ms]: the whole flight's p50 / p99 / max."""
    if not lat.get("count"):
        return "no samples"
    p50, p99, top = (_ms(ms(lat, k)) for k in ("run_p50_s", "run_p99_s", "max_s"))
    return f"p50 {p50} / p99 {p99} / max {top} ms over {lat['count']} setpoints"


def _ms(x: float | None) -> str:
    return "n/a" if x is None or math.isnan(x) else f"{x:.2f}"


def _cores_line(r: dict[str, Any]) -> str:
    return ", ".join(f"{k} {v:.2f}" for k, v in r["flight_cores"].items())


def _describe_fleet(r: dict[str, Any], what: str) -> str:
    acc, floor = r["access_rtt_fleet_ms"], r["machine_floor"]
    ci = "[" + ", ".join("?" if e is None else f"{e:.2f}" for e in acc["p99_ci95"]) + "] ms"
    return (
        f"fleet N={r['n']} ({r['duration_s']:g} s{what}): access p50 "
        f"{_ms(r['access_rtt_p50_ms_median_over_agents'])} ms, p99 "
        f"{_ms(r['access_rtt_p99_ms_worst_agent'])} ms (worst agent), all {acc['n']} accesses "
        f"p50 {_ms(acc['p50'])} / p99 {_ms(acc['p99'])} ms (95 % interval {ci}); "
        f"pose->setpoint {_latency_ms(r['pose_to_setpoint'])}; agent CPU "
        f"{_ms(r['agent_cpu_s_mean'])} s, RSS {_ms(r['agent_rss_mb_mean'])} MB; machine floor "
        f"meanwhile: random-instant wait p99 {floor['random_wait_p99_ms']:.2f} ms, "
        f"{floor['stalls_over_10ms']} stalls > 10 ms; cores in flight: {_cores_line(r)}"
    )


def table(res: dict[str, Any]) -> str:
    """The A/B of every fleet size: per chain and side, pose -> setpoint p50 / p99 [ms]
    (medians over the rounds), cores, and the p99's ratio to the first side."""
    variants = res["plan"]["variants"]
    head = (
        f"{'N':>3} {'chain':<6} {'side':<14} {'p50':>8} {'p99':>8} {'target':>7} "
        f"{'cores':>6} {'p99 / ' + variants[0]:>14}"
    )
    lines = ["pose -> setpoint [ms] on each side of the A/B (medians over the rounds)", head]
    lines.append("-" * len(head))
    rows = [("floor", r) for r in res.get("fleet_floor_ab", [])]
    rows += [("fleet", r) for r in res.get("qos_ab", [])]
    for chain, r in sorted(rows, key=lambda cr: (cr[1]["n"], cr[0])):
        ratios = r[f"ratio_over_{variants[0]}"]
        for v in variants:
            f, ratio = r[v], ratios[v]["p99_ms"] if v in ratios else 1.0
            lines.append(
                f"{r['n']:>3} {chain:<6} {v:<14} {_ms(f['p50_ms']):>8} {_ms(f['p99_ms']):>8} "
                f"{_ms(r['target_p99_ms']):>7} {_ms(f['cores']):>6} {_ms(ratio):>14}"
            )
    return "\n".join(lines)


def _isolation_section(res: dict[str, Any], plan: Plan) -> None:
    load = (plan.samples, plan.clients, plan.access_s)
    res["isolation_variants"] = [isolation(*load, direct=d) for d in plan.links]
    res["isolation"] = res["isolation_variants"][0]
    for i in res["isolation_variants"]:
        print(
            f"isolation ({'direct link' if i['direct_link'] else 'via the router'}): access p50 "
            f"{i['access_rtt_p50_ms']:.3f} / p99 {i['access_rtt_p99_ms']:.3f} ms; "
            f"{i['throughput_accesses_per_s']:.0f} accesses/s with {i['throughput_clients']} "
            f"clients (cloud CPU {i['throughput_cloud_cpu_pct']:.0f} %, router "
            f"{i['throughput_router_cpu_pct']:.0f} %, {i['cloud_cpu_per_access_us']:.0f} us of "
            f"cloud CPU per access)"
        )
    warmup, window = plan.capacity_s
    res["capacity"] = sweep(plan.shapes, warmup=warmup, duration=window)
    for c in res["capacity"]["runs"]:
        print(
            f"capacity ({c['load_processes']} load processes, {c['agents_in_flight']} agents in "
            f"flight): {c['accesses_per_s']:.0f} accesses/s, p50 {c['access_rtt_p50_ms']:.2f} / "
            f"p99 {c['access_rtt_p99_ms']:.1f} ms, {c['cloud_cpu_per_access_us']:.0f} us of "
            f"cloud CPU per access; CPU % {c['cpu_pct']}; {c['error_count']} errors"
        )
    res["transport_floor"] = [transport_floor(*load, direct=d) for d in plan.links]
    for b in res["transport_floor"]:
        print(
            f"transport floor ({'straight to the server' if b['direct'] else 'via the router'}):"
            f" access p50 {b['access_rtt_p50_ms']:.3f} / p99 {b['access_rtt_p99_ms']:.3f} ms; "
            f"{b['throughput_accesses_per_s']:.0f} accesses/s; "
            f"{b['server_cpu_per_access_us']:.0f} us of server CPU per access"
        )


def _fleet_section(res: dict[str, Any], plan: Plan, tmp: Path) -> None:
    """Per fleet size, its floor and then the fleet itself on each side of the A/B."""

    def floor(n: int, v: str, k: int) -> dict[str, Any]:
        qos, runtime = _side(v)
        r = fleet_floor(n, plan.floor_s, qos=qos, runtime=runtime)
        print(describe(r), flush=True)
        return r

    def fleet(n: int, v: str, k: int) -> dict[str, Any]:
        r = fleet_run(n, plan.flight(n), tmp / f"{v}-{n}-{k}", VARIANTS[v])
        latency, all_cores = _latency_ms(r["pose_to_setpoint"]), r["flight_cores"]["all"]
        head = f"fleet N={n} ({plan.flight(n):g} s, {v})"
        print(f"{head}: pose->setpoint {latency}; cores {all_cores:.2f}")
        return r

    for key in ("fleet_floor_ab", "fleet_floor", "qos_ab", "fleet"):
        res[key] = []
    for n in plan.sizes:
        ab, first = _ab(n, plan.pairs, plan.variants, partial(floor, n), _floor_point)
        res["fleet_floor_ab"].append(ab)
        res["fleet_floor"].append(first)
        ab, first = _ab(n, plan.pairs, plan.variants, partial(fleet, n), _fleet_point)
        res["qos_ab"].append(ab)
        res["fleet"].append(first)
        print(_describe_fleet(first, f", {plan.variants[0]}"), flush=True)


def _extras_section(res: dict[str, Any], plan: Plan, tmp: Path) -> None:
    small, large = min(plan.sizes), max(plan.sizes)
    r = res["fleet_recorded"] = fleet_run(
        small, plan.flight(small), tmp / "recorded", recording=True
    )
    print(_describe_fleet(r, " with the rerun recording on"))
    if large > small:  # the largest with agents at half the mocap
        thin = {"rates.agent_pose_hz": "50", "rates.control_hz": "25"}
        r = res["fleet_half_pose_rate"] = fleet_run(large, plan.duration, tmp / "thin", thin)
        print(
            f"fleet N={large} ({plan.duration:g} s) taking every other mocap frame: "
            f"pose->setpoint {_latency_ms(r['pose_to_setpoint'])}; cores {_cores_line(r)}"
        )
    res["fleet_floor_in_callback"] = fleet_floor(large, plan.floor_s, in_callback=True)
    print(describe(res["fleet_floor_in_callback"]))
    if large > small:  # the floor of the fleet at half the mocap
        res["fleet_floor_half_pose_rate"] = fleet_floor(large, plan.floor_s, hz=50.0)
        print(describe(res["fleet_floor_half_pose_rate"]))


def main(out: Path, plan: Plan | None = None) -> dict[str, Any]:
    """Everything ``circumnav bench runtime`` measures under ``plan`` (default: the full
    bench); writes the JSON to ``out`` and returns it."""
    plan = plan or Plan()
    if not plan.sizes or plan.pairs < 1 or not set(plan.variants) <= VARIANTS.keys():
        raise ValueError(
            f"expected fleet sizes, a round and sides among {list(VARIANTS)}: {plan!r}"
        )
    floor = machine_floor(plan.machine_s)
    print(
        f"machine floor (idle, {plan.machine_s:g} s of 1 ms sleeps): oversleep p99 "
        f"{floor['oversleep_p99_ms']:.2f} ms, max {floor['oversleep_max_ms']:.1f} ms, "
        f"{floor['stalls_over_10ms']} stalls > 10 ms; random-instant wait p99 "
        f"{floor['random_wait_p99_ms']:.2f} ms"
    )
    sides = {v: _side(v) for v in plan.variants}
    res: dict[str, Any] = {
        "plan": asdict(plan),
        "machine_floor_idle": floor,
        "sides": {v: {"qos": asdict(q), "zenoh_runtime": rt} for v, (q, rt) in sides.items()},
    }
    _isolation_section(res, plan)
    with tempfile.TemporaryDirectory() as tmp:
        _fleet_section(res, plan, Path(tmp))
        if plan.extras:
            _extras_section(res, plan, Path(tmp))
    print(table(res))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2, default=str))
    print(f"wrote {out}")
    return res
