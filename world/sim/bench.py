"""``circumnav bench sim``: the whole ``circumnav sim paper`` process (cold and warm), events
per second, the Section VII-A table time, scaling in N, T.

Timings are medians of repeated runs (the machine is shared and noisy); the first call in this
process compiles or loads the numba kernel and is reported apart as ``compile_s``.  The whole
process is run as a subprocess: "cold" with an empty numba cache (a fresh install: every
kernel compiled), "warm" with that cache filled; wall time and the CPU time it used.
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from agent.core.graph import ring_constants
from agent.core.params import ControlParams, RuleAParams
from world.sim.experiment import Batch, run_batch, scenario_for
from world.sim.reference import simulate

BASE = ControlParams(n=5, d_star=1.0, kappa=1.0, alpha=0.5)


def _median_time(fn, repeats: int) -> tuple[float, object]:  # type: ignore[no-untyped-def]
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


PAPER_TARGETS_S = {"cold": 4.0, "warm": 1.5}


def _timed_process(argv: list[str], env: dict[str, str], cwd: str) -> tuple[float, float]:
    """(wall, CPU) seconds of one child process (and its children)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(argv, env=env, cwd=cwd, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def whole_process(repeats: int = 3, pythonpath: str | None = None) -> dict[str, object]:
    """``circumnav sim paper`` as a whole process: medians of ``repeats`` cold runs (each with
    a new, empty numba cache) and of ``repeats`` warm runs (on the last cache).  The child runs
    in a scratch folder, so ``pythonpath`` can put another copy of the code first."""
    out: dict[str, object] = {"command": "python -m deploy.cli sim paper --no-progress"}
    with tempfile.TemporaryDirectory(prefix="circumnav-bench-") as tmp:
        env = dict(os.environ)
        if pythonpath:
            env["PYTHONPATH"] = pythonpath
        argv = [sys.executable, "-m", "deploy.cli", "sim", "paper", "--no-progress"]
        argv += ["--out", os.path.join(tmp, "paper")]
        for kind in ("cold", "warm"):
            walls, cpus = [], []
            for k in range(repeats):
                if kind == "cold":
                    env["NUMBA_CACHE_DIR"] = os.path.join(tmp, f"numba{k}")
                wall, cpu = _timed_process(argv, env, tmp)
                walls.append(wall)
                cpus.append(cpu)
            out[kind] = {
                "wall_s_median": statistics.median(walls),
                "cpu_s_median": statistics.median(cpus),
                "wall_s": walls,
                "target_s": PAPER_TARGETS_S[kind],
                "meets_target": statistics.median(walls) <= PAPER_TARGETS_S[kind],
            }
    return out


def params_for(n: int, rule: str) -> ControlParams:
    """The VII-A gains at any N; Rule A's λ_ς is kept below κλ(N) (0.98 κλ for N > 5)."""
    p = replace(BASE, n=n, rule=rule)  # type: ignore[arg-type]
    if rule == "A" and n != 5:
        lam = ring_constants(n, p.kappa).lam
        p = replace(p, rule_a=RuleAParams(lambda_sigma=0.98 * p.kappa * lam))
    return p


def bench(repeats: int = 5, quick: bool = False) -> dict[str, object]:
    paper = whole_process(2 if quick else 3)
    seeds = tuple(range(100))
    t0 = time.perf_counter()
    run_batch(Batch(replace(BASE, rule="A"), (0,), 1.0))
    compile_s = time.perf_counter() - t0

    def table() -> list:  # type: ignore[type-arg]
        return [run_batch(Batch(replace(BASE, rule=r), seeds, 25.0)) for r in "AB"]

    table_s, recs = _median_time(table, repeats)
    events = sum(r.events for group in recs for r in group)  # type: ignore[union-attr]
    accesses = sum(r.accesses_total for group in recs for r in group)  # type: ignore[union-attr]

    # the plain core on the same work, a few runs (it is ~100x slower)
    ref_runs = 3 if quick else 10
    ref_s = 0.0
    ref_events = 0
    for rule in "AB":
        b = Batch(replace(BASE, rule=rule), tuple(range(ref_runs)), 25.0, engine="reference")
        t1 = time.perf_counter()
        for s in b.seeds:
            ref_events += simulate(scenario_for(b, s), s).record.events
        ref_s += time.perf_counter() - t1

    scaling_n = []
    for n in (5, 50, 500):
        for rule in "AB":
            b = Batch(params_for(n, rule), tuple(range(4 if n == 500 else 10)), 25.0)
            el, rs = _median_time(lambda b=b: run_batch(b), 1 if n == 500 else 3)
            ev = sum(r.events for r in rs)  # type: ignore[union-attr]
            scaling_n.append(
                {
                    "n": n,
                    "rule": rule,
                    "runs": len(b.seeds),
                    "wall_s": el,
                    "events": ev,
                    "events_per_s": ev / el,
                }
            )
    scaling_t = []
    for horizon in (25.0, 50.0, 100.0) if quick else (25.0, 50.0, 100.0, 200.0):
        for rule in "AB":
            b = Batch(replace(BASE, rule=rule), tuple(range(20)), horizon)  # type: ignore[arg-type]
            el, rs = _median_time(lambda b=b: run_batch(b), 3)
            ev = sum(r.events for r in rs)  # type: ignore[union-attr]
            scaling_t.append(
                {
                    "horizon": horizon,
                    "rule": rule,
                    "runs": 20,
                    "wall_s": el,
                    "events": ev,
                    "events_per_s": ev / el,
                }
            )
    return {
        "sim_paper_process": paper,
        "table_vii_a": {
            "runs": 200,
            "wall_s_median": table_s,
            "repeats": repeats,
            "target_s": 1.0,
            "meets_target": table_s <= 1.0,
            "events": events,
            "accesses": accesses,
            "events_per_s": events / table_s,
        },
        "compile_s": compile_s,
        "reference_core": {
            "runs": 2 * ref_runs,
            "events": ref_events,
            "wall_s": ref_s,
            "events_per_s": ref_events / ref_s,
            "us_per_event": 1e6 * ref_s / ref_events,
        },
        "speedup_vs_reference": (events / table_s) / (ref_events / ref_s),
        "scaling_n": scaling_n,
        "scaling_horizon": scaling_t,
        "cores": __import__("os").cpu_count(),
        "numpy": np.__version__,
    }


def print_bench(res: dict[str, object]) -> None:
    pp = res["sim_paper_process"]
    for kind in ("cold", "warm"):
        k = pp[kind]  # type: ignore[index]
        print(
            f"circumnav sim paper, whole process, {kind}: median {k['wall_s_median']:.2f} s "
            f"wall, {k['cpu_s_median']:.2f} s CPU (target <= {k['target_s']:g} s: "
            f"{'met' if k['meets_target'] else 'MISSED'})"
        )
    t = res["table_vii_a"]
    r = res["reference_core"]
    print(
        f"Section VII-A table (200 runs x 25 s): median {t['wall_s_median']:.3f} s "  # type: ignore[index]
        f"over {t['repeats']} repeats (target <= 1 s: {'met' if t['meets_target'] else 'MISSED'})"
    )  # type: ignore[index]
    print(
        f"  {t['events']:,} events, {t['events_per_s'] / 1e6:.2f} M events/s; "  # type: ignore[index]
        f"numba compile (first call) {res['compile_s']:.1f} s"
    )
    print(
        f"  plain core: {r['us_per_event']:.1f} us/event;"
        f" speed-up {res['speedup_vs_reference']:.0f}x"
    )  # type: ignore[index]
    print("scaling with N (T = 25 s):")
    for row in res["scaling_n"]:  # type: ignore[union-attr]
        print(
            f"  N={row['n']:4d} rule {row['rule']}: {row['runs']} runs {row['wall_s']:.3f} s, "
            f"{row['events']:,} events, {row['events_per_s'] / 1e6:.2f} M events/s"
        )
    print("scaling with T (N = 5, 20 runs):")
    for row in res["scaling_horizon"]:  # type: ignore[union-attr]
        print(
            f"  T={row['horizon']:6.0f} rule {row['rule']}: {row['wall_s']:.3f} s, "
            f"{row['events']:,} events"
        )


def main(out: Path, repeats: int, quick: bool) -> dict[str, object]:
    res = bench(repeats, quick)
    print_bench(res)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")
    return res
