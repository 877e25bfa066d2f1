"""What every benchmark of :mod:`deploy.bench` shares: quantiles (nearest-rank, as the radio's
latency windows report them), CPU accounting, the machine's wake-up floor, and the start and
stop of a bench's processes (docs/RUNTIME.md)."""

from __future__ import annotations

import math
import queue
import select
import statistics
import time
from pathlib import Path
from typing import Any, Final

import numpy as np

from deploy.base.config import QosSection
from deploy.base.ports import free_port
from deploy.launch.supervise import Supervisor, ready_file

READY_TIMEOUT_S: Final = 120.0
"""Bound on every start-up wait of a bench's own processes [s] (50 processes on two cores)."""

ZENOH_DEFAULTS: Final = QosSection(express=False, priority="data", drop_poses=False)
"""Zenoh's default priority, no express, and every hot publisher BLOCK (the bench's
``zenoh_default`` side)."""


def loopback() -> str:
    """A fresh TCP endpoint on loopback."""
    return f"tcp/127.0.0.1:{free_port()}"


FIGURES: Final = ("p50_ms", "p99_ms", "cores")
"""What an A/B compares of each flight: latency p50 and p99 [ms] and the cores used."""


def medians(runs: list[dict[str, Any]]) -> dict[str, float | None]:
    """Per figure of :data:`FIGURES`, the median over ``runs`` of the values that are there
    (not None, not NaN); None if none is."""
    out = {}
    for k in FIGURES:
        ok = [float(x) for r in runs if (x := r[k]) is not None and not math.isnan(x)]
        out[k] = statistics.median(ok) if ok else None
    return out


def ms(summary: dict[str, Any], key: str) -> float | None:
    """``summary[key]`` [s] in ms; None if absent."""
    return None if summary.get(key) is None else 1e3 * summary[key]


def pct(xs: list[float], q: float) -> float:
    """The nearest-rank ``q``-quantile (``q`` in [0, 1]) of ``xs``; NaN for no samples."""
    if not xs:
        return math.nan
    return float(np.quantile(np.asarray(xs, dtype=float), q, method="inverted_cdf"))


def quantile_ci(
    xs: list[float], q: float, level: float = 0.95
) -> tuple[float | None, float | None] | None:
    """A distribution-free ``level`` confidence interval of the ``q``-quantile from the order
    statistics (the count below the true quantile is Binomial(n, q)); an end is None when
    ``xs`` is too small to bound that side; None for no samples."""
    n = len(xs)
    if n == 0:
        return None
    from scipy.stats import binom

    s, a = sorted(xs), (1.0 - level) / 2.0
    k = np.arange(1, n + 1)
    below = binom.cdf(k - 1, n, q)  # P(B < k): x_(k) (1-based) <= Q exactly when B >= k
    lows = k[below <= a]  # P(x_(lo) <= Q) = 1 - P(B < lo) >= 1 - a
    highs = k[below >= 1.0 - a]  # P(x_(hi) >= Q) >= P(B < hi) >= 1 - a
    return (s[lows[-1] - 1] if lows.size else None), (s[highs[0] - 1] if highs.size else None)


def quantiles_ms(xs: list[float]) -> dict[str, Any]:
    """Count, p50, p99, max [ms] of round trips [s] and the p99's 95 % interval ``p99_ci95``."""
    ci = quantile_ci(xs, 0.99) or (None, None)
    return {
        "n": len(xs),
        "p50": 1e3 * pct(xs, 0.5),
        "p99": 1e3 * pct(xs, 0.99),
        "max": 1e3 * max(xs) if xs else math.nan,
        "p99_ci95": [None if end is None else 1e3 * end for end in ci],
    }


def cores(cpu0: dict[str, float], cpu1: dict[str, float], window: float) -> dict[str, float]:
    """Cores used [CPU s / s] over ``window`` s between two readings of CPU time [s] by process
    (``agent-*`` summed and averaged, the others each, ``all``); one seen at one end is left out."""
    used = {k: (cpu1[k] - cpu0[k]) / window for k in cpu0.keys() & cpu1.keys()}
    agents = [v for k, v in used.items() if k.startswith("agent-")]
    out = {k: v for k, v in sorted(used.items()) if not k.startswith("agent-")}
    out["agents_total"] = sum(agents)
    out["agent_mean"] = statistics.mean(agents) if agents else math.nan
    out["all"] = sum(used.values())
    return out


def machine_floor(duration: float, period: float = 1e-3) -> dict[str, float]:
    """How late this machine wakes a thread sleeping ``period`` [s] in ``select``, over
    ``duration`` [s]; ``random_wait_p99_ms`` bounds from below every p99 latency sampled here."""
    stalls: list[float] = []
    t0 = last = time.monotonic()
    wakeups = 0
    while last - t0 < duration:
        select.select([], [], [], period)
        now = time.monotonic()
        if (late := now - last - period) > 0.0:
            stalls.append(late)
        last = now
        wakeups += 1
    total = last - t0
    long = [x for x in stalls if x > 0.01]
    return {
        "duration_s": round(total, 3),
        "wakeups": wakeups,
        "oversleep_p50_ms": 1e3 * pct(stalls, 0.5),
        "oversleep_p99_ms": 1e3 * pct(stalls, 0.99),
        "oversleep_max_ms": 1e3 * max(stalls, default=0.0),
        "stalls_over_10ms": len(long),
        "time_in_stalls_over_10ms_pct": 100.0 * sum(long) / total,
        "random_wait_p99_ms": 1e3 * residual_wait_quantile(stalls, total, 0.99),
    }


def residual_wait_quantile(stalls: list[float], total: float, q: float) -> float:
    """The ``q`` quantile of the wait [s] of an event at a uniformly random instant of ``total``
    [s] with these stalls: P(wait > x) = Σ max(L - x, 0) / total (bisection)."""
    s = np.asarray(stalls, dtype=float)
    lo, hi = 0.0, float(s.max()) if s.size else 0.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        exceed = float(np.clip(s - mid, 0.0, None).sum()) / total
        lo, hi = (mid, hi) if exceed > 1.0 - q else (lo, mid)
    return hi


def start_router(sup: Supervisor, router: str, tmp: Path, runtime: str = "single") -> None:
    """A bench's Zenoh router listening on ``router`` (``zenoh.runtime`` ``runtime``), ready."""
    ready = tmp / "router.ready"
    argv = ["--listen", router, "--ready-file", str(ready), "--zenoh-runtime", runtime]
    sup.start("router", ["deploy.launch.router", *argv]).wait_ready(ready_file(ready), 20)


def start_cloud(
    sup: Supervisor,
    tmp: Path,
    fleet: str,
    n: int,
    router: str,
    durability: str,
    listen: str | None,
    qos: QosSection | None = None,
) -> None:
    """A bench's cloud of ``n`` rows connected to ``router`` (and serving its direct link on
    ``listen``), its replies with ``qos`` (default: the config's), ready."""
    qos = qos or QosSection()
    ready = tmp / "cloud.ready"
    argv = ["--fleet", fleet, "--n", str(n), "--db", str(tmp / "cloud.sqlite")]
    argv += ["--connect", router, "--durability", durability, "--ready-file", str(ready)]
    argv += ["--qos-priority", qos.priority, "--qos-express" if qos.express else "--no-qos-express"]
    argv += ["--access-listen", listen] if listen else []
    sup.start("cloud", ["cloud", *argv]).wait_ready(ready_file(ready), 20)


def await_items(
    q: Any, count: int, procs: dict[str, Any], timeout: float = READY_TIMEOUT_S
) -> list[Any]:
    """``count`` items from ``q`` within ``timeout`` [s]; fails as soon as one of ``procs``
    (multiprocessing processes by name) has died."""
    got: list[Any] = []
    deadline = time.monotonic() + timeout
    while len(got) < count:
        try:
            got.append(q.get(timeout=0.5))
            continue
        except queue.Empty:
            pass
        dead = [k for k, pr in procs.items() if pr.exitcode is not None]
        if dead or time.monotonic() > deadline:
            why = f"{', '.join(dead)} exited" if dead else f"{timeout:.0f} s passed"
            raise RuntimeError(f"{len(got)} of {count} expected reports arrived ({why})")
    return got


def stop_all(stop: Any, procs: dict[str, Any], grace: float) -> None:
    """Set ``stop`` (if any), give every process ``grace`` seconds to end, kill the ones that
    do not."""
    if stop is not None:
        stop.set()
    for pr in procs.values():
        pr.join(grace)
        if pr.is_alive():
            pr.kill()
            pr.join(5)
