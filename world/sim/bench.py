"""``circumnav bench sim``: the whole ``circumnav sim paper`` process cold and warm (optionally
against another checkout), the Section VII-A table time, events per second, the kernel run by
the interpreter, scaling in N and T.  Timings are medians of repeats; "cold" runs a copy of the
packages without ``__pycache__`` (Python compiles every module, numba the kernel), "warm" runs
that copy again.
"""

import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from world.sim.experiment import Batch, params_for, run_batch

PACKAGES = ("agent", "cloud", "world", "radio", "deploy")
ROOT = Path(__file__).resolve().parents[2]
PAPER_TARGETS_S = {"cold": 4.0, "warm": 1.5}
PAPER_ARGV = ("-m", "deploy.cli", "sim", "paper", "--no-progress")


def _median_time(fn, repeats: int) -> tuple[float, Any]:  # type: ignore[no-untyped-def]
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def fresh_copy(checkout: Path, dest: Path) -> Path:
    """``checkout``'s packages in ``dest`` without bytecode or kept kernels: a fresh install."""
    for name in PACKAGES:
        if not (checkout / name).is_dir():
            raise ValueError(f"checkout {checkout}: no package folder {name!r}")
        shutil.copytree(checkout / name, dest / name, ignore=shutil.ignore_patterns("__pycache__"))
    return dest


def _timed_process(src: Path, out: Path) -> tuple[float, float]:
    """(wall, CPU) seconds of ``sim paper`` importing the packages in ``src`` (and children)."""
    unset = ("NUMBA_CACHE_DIR", "PYTHONPATH", "PYTHONDONTWRITEBYTECODE")
    env = {k: v for k, v in os.environ.items() if k not in unset}
    env["PYTHONPATH"] = str(src)  # ahead of the installed (editable) packages
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    argv = [sys.executable, *PAPER_ARGV, "--out", str(out)]
    subprocess.run(argv, env=env, cwd=src, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _summary(runs: list[tuple[float, float]], kind: str) -> dict[str, object]:
    wall = statistics.median(w for w, _ in runs)
    return {
        "wall_s_median": wall,
        "cpu_s_median": statistics.median(c for _, c in runs),
        "wall_s": [w for w, _ in runs],
        "target_s": PAPER_TARGETS_S[kind],
        "meets_target": wall <= PAPER_TARGETS_S[kind],
    }


def whole_process(repeats: int = 3, baseline: Path | None = None) -> dict[str, object]:
    """``circumnav sim paper`` as a child process: medians of ``repeats`` cold runs, each on a
    fresh copy of the packages, and of ``repeats`` warm runs on the last; with ``baseline`` (a
    checkout), its copies too, run in turn with this one's."""
    sides = {"this": ROOT} | ({"baseline": baseline} if baseline is not None else {})
    runs: defaultdict[tuple[str, str], list[tuple[float, float]]] = defaultdict(list)
    with tempfile.TemporaryDirectory(prefix="circumnav-bench-") as tmp:
        last: dict[str, Path] = {}
        for k in range(repeats):
            for side, checkout in sides.items():
                last[side] = fresh_copy(checkout, Path(tmp) / f"{side}{k}")
                runs[side, "cold"].append(_timed_process(last[side], Path(tmp) / "paper"))
        for _ in range(repeats):
            for side in sides:
                runs[side, "warm"].append(_timed_process(last[side], Path(tmp) / "paper"))
    out: dict[str, Any] = {"command": "python " + " ".join(PAPER_ARGV), "repeats": repeats}
    for side, checkout in sides.items():
        res = {kind: _summary(runs[side, kind], kind) for kind in ("cold", "warm")}
        out |= res if side == "this" else {"baseline": {"checkout": str(checkout), **res}}
    return out


def interpreted_table(runs_a: int = 2, runs_b: int = 20) -> dict[str, float]:
    """The table's kernel run by the interpreter (``NUMBA_DISABLE_JIT=1``, a child process):
    seconds per 100 runs of each rule, from ``runs_a`` and ``runs_b`` runs."""
    code = (
        "import json, time\n"
        "from world.sim.experiment import Batch, params_for, run_batch\n"
        "out = {}\n"
        f"for rule, runs in (('A', {runs_a}), ('B', {runs_b})):\n"
        "    t0 = time.perf_counter()\n"
        "    run_batch(Batch(params_for(rule, 5), tuple(range(runs)), 25.0))\n"
        "    out[rule] = 100 * (time.perf_counter() - t0) / runs\n"
        "print(json.dumps(out))\n"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    done = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True)
    per_100 = json.loads(done.stdout)
    return {"runs_a": runs_a, "runs_b": runs_b, **{f"s_per_100_runs_{r}": per_100[r] for r in "AB"}}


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


def bench(repeats: int = 5, quick: bool = False, baseline: Path | None = None) -> dict[str, object]:
    paper = whole_process(2 if quick else 3, baseline)
    first_s, _ = _median_time(lambda: run_batch(Batch(params_for("A", 5), (0,), 1.0)), 1)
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
        "first_call_s": first_s,
        "interpreted": interpreted_table(1 if quick else 2, 10 if quick else 20),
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


def _print_process(res: dict[str, Any]) -> None:
    base = res.get("baseline")
    for kind in ("cold", "warm"):
        k = res[kind]
        line = (
            f"circumnav sim paper, whole process, {kind}: median {k['wall_s_median']:.2f} s "
            f"wall, {k['cpu_s_median']:.2f} s CPU (target <= {k['target_s']:g} s: "
            f"{'met' if k['meets_target'] else 'MISSED'})"
        )
        if base is not None:
            b = base[kind]
            line += f"; baseline {b['wall_s_median']:.2f} s wall, {b['cpu_s_median']:.2f} s CPU"
        print(line)
    if base is not None:
        print(f"  baseline: {base['checkout']}")


def print_bench(res: dict[str, Any]) -> None:
    _print_process(res["sim_paper_process"])
    t, r, i = res["table_vii_a"], res["reference_core"], res["interpreted"]
    print(
        f"Section VII-A table (200 runs x 25 s): median {t['wall_s_median']:.3f} s over "
        f"{t['repeats']} repeats (target <= 1 s: {'met' if t['meets_target'] else 'MISSED'})\n"
        f"  {t['events']:,} events, {t['events_per_s'] / 1e6:.2f} M events/s; "
        f"first call (kernel loaded or compiled) {res['first_call_s']:.2f} s\n"
        f"  the kernel interpreted (NUMBA_DISABLE_JIT=1): {i['s_per_100_runs_A']:.1f} s per 100 "
        f"runs of Rule A, {i['s_per_100_runs_B']:.2f} s of Rule B\n"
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


def main(out: Path, repeats: int, quick: bool, baseline: Path | None = None) -> dict[str, object]:
    res = bench(repeats, quick, baseline)
    print_bench(res)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")
    return res
