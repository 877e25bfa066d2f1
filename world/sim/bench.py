"""``circumnav bench sim``: the whole ``circumnav sim paper`` process (cold and warm), events
per second, the Section VII-A table time, scaling in N, T.

Timings are medians of repeats; the first call (compiling or loading the kernel) is
``compile_s``.  "Cold": an empty numba cache (a fresh install); "warm": that cache filled.
"""

import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from world.sim.experiment import Batch, params_for, run_batch


def _median_time(fn, repeats: int) -> tuple[float, Any]:  # type: ignore[no-untyped-def]
    times, out = [], None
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


def whole_process(repeats: int = 3) -> dict[str, object]:
    """``circumnav sim paper`` as a child process in a scratch folder: medians of ``repeats``
    cold runs, each with a new empty numba cache, and of ``repeats`` warm runs on the last."""
    out: dict[str, object] = {"command": "python -m deploy.cli sim paper --no-progress"}
    with tempfile.TemporaryDirectory(prefix="circumnav-bench-") as tmp:
        env = dict(os.environ)
        argv = [sys.executable, "-m", "deploy.cli", "sim", "paper", "--no-progress"]
        argv += ["--out", os.path.join(tmp, "paper")]
        for kind in ("cold", "warm"):
            runs = []
            for k in range(repeats):
                if kind == "cold":
                    env["NUMBA_CACHE_DIR"] = os.path.join(tmp, f"numba{k}")
                runs.append(_timed_process(argv, env, tmp))
            wall = statistics.median(w for w, _ in runs)
            out[kind] = {
                "wall_s_median": wall,
                "cpu_s_median": statistics.median(c for _, c in runs),
                "wall_s": [w for w, _ in runs],
                "target_s": PAPER_TARGETS_S[kind],
                "meets_target": wall <= PAPER_TARGETS_S[kind],
            }
    return out


def _scaling(key: str, value: object, b: Batch, repeats: int) -> dict[str, object]:
    el, rs = _median_time(lambda: run_batch(b), repeats)
    ev = sum(r.events for r in rs)
    return {
        key: value,
        "rule": b.params.rule,
        "runs": len(b.seeds),
        "wall_s": el,
        "events": ev,
        "events_per_s": ev / el,
    }


def bench(repeats: int = 5, quick: bool = False) -> dict[str, object]:
    paper = whole_process(2 if quick else 3)
    compile_s, _ = _median_time(lambda: run_batch(Batch(params_for("A", 5), (0,), 1.0)), 1)
    table = [Batch(params_for(r, 5), tuple(range(100)), 25.0) for r in "AB"]
    table_s, recs = _median_time(lambda: [run_batch(b) for b in table], repeats)
    events = sum(r.events for group in recs for r in group)
    accesses = sum(r.accesses_total for group in recs for r in group)

    # the plain core on the same work, a few runs (it is ~100x slower)
    ref_runs = 3 if quick else 10
    ref = [Batch(params_for(r, 5), tuple(range(ref_runs)), 25.0, engine="reference") for r in "AB"]
    ref_s, ref_recs = _median_time(lambda: [run_batch(b) for b in ref], 1)
    ref_events = sum(r.events for group in ref_recs for r in group)

    scaling_n = [
        _scaling("n", n, Batch(params_for(rule, n), tuple(range(runs)), 25.0), 1 if n == 500 else 3)
        for n, runs in ((5, 10), (50, 10), (500, 4))
        for rule in "AB"
    ]
    horizons = (25.0, 50.0, 100.0) if quick else (25.0, 50.0, 100.0, 200.0)
    scaling_t = [
        _scaling("horizon", h, Batch(params_for(rule, 5), tuple(range(20)), h), 3)
        for h in horizons
        for rule in "AB"
    ]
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
        "cores": os.cpu_count(),
        "numpy": np.__version__,
    }


def print_bench(res: dict[str, Any]) -> None:
    for kind in ("cold", "warm"):
        k = res["sim_paper_process"][kind]
        print(
            f"circumnav sim paper, whole process, {kind}: median {k['wall_s_median']:.2f} s "
            f"wall, {k['cpu_s_median']:.2f} s CPU (target <= {k['target_s']:g} s: "
            f"{'met' if k['meets_target'] else 'MISSED'})"
        )
    t, r = res["table_vii_a"], res["reference_core"]
    print(
        f"Section VII-A table (200 runs x 25 s): median {t['wall_s_median']:.3f} s over "
        f"{t['repeats']} repeats (target <= 1 s: {'met' if t['meets_target'] else 'MISSED'})\n"
        f"  {t['events']:,} events, {t['events_per_s'] / 1e6:.2f} M events/s; "
        f"numba compile (first call) {res['compile_s']:.1f} s\n"
        f"  plain core: {r['us_per_event']:.1f} us/event; "
        f"speed-up {res['speedup_vs_reference']:.0f}x\nscaling with N (T = 25 s):"
    )
    for row in res["scaling_n"]:
        print(
            f"  N={row['n']:4d} rule {row['rule']}: {row['runs']} runs {row['wall_s']:.3f} s, "
            f"{row['events']:,} events, {row['events_per_s'] / 1e6:.2f} M events/s"
        )
    print("scaling with T (N = 5, 20 runs):")
    for row in res["scaling_horizon"]:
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
