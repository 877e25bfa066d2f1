"""What every benchmark of :mod:`deploy.bench` shares: quantiles, CPU accounting, the
machine's wake-up floor, and the start and stop of the processes a bench runs.

Quantiles are nearest-rank (numpy's ``inverted_cdf``: the smallest sample with at least a
fraction ``q`` of the samples at or below it), as the radio's latency windows report them.
"""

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
from deploy.launch.supervise import Supervisor, ready_file

READY_TIMEOUT_S: Final = 120.0
"""Bound on every start-up wait of a bench's own processes (50 processes importing Zenoh on
two cores take tens of seconds)."""

ZENOH_DEFAULTS: Final = QosSection(express=False, priority="data", drop_poses=False)
"""Zenoh's own publisher defaults as a ``zenoh.qos`` section (no express, priority ``data``,
congestion control BLOCK for poses too)."""

ZENOH_DEFAULT_QOS: Final = {
    "zenoh.qos.express": "false",
    "zenoh.qos.priority": "data",
    "zenoh.qos.drop_poses": "false",
}
"""The overrides that give a fleet's hot-path publishers :data:`ZENOH_DEFAULTS`."""


def pct(xs: list[float], q: float) -> float:
    """The nearest-rank ``q``-quantile (``q`` in [0, 1]) of ``xs``; NaN for no samples."""
    if not xs:
        return math.nan
    return float(np.quantile(np.asarray(xs, dtype=float), q, method="inverted_cdf"))


def quantile_ci(
    xs: list[float], q: float, level: float = 0.95
) -> tuple[float | None, float | None] | None:
    """A distribution-free ``level`` confidence interval of the ``q``-quantile of the
    population that ``xs`` samples, from its order statistics: the number of samples below the
    true quantile is Binomial(n, q).  An end is None when ``xs`` is too small to bound it on
    that side (the upper end of a p99 at 95 %: fewer than 367 samples, as 0.99^n > 2.5 %);
    None for no samples."""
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
    """p50, p99 and max [ms] of round trips [s], with their count and the p99's 95 %
    confidence interval (``p99_ci95``: [low, high], an end None when the samples cannot bound
    it, see :func:`quantile_ci`)."""
    ci = quantile_ci(xs, 0.99) or (None, None)
    return {"n": len(xs), "p50": 1e3 * pct(xs, 0.5), "p99": 1e3 * pct(xs, 0.99),
            "max": 1e3 * max(xs) if xs else math.nan,
            "p99_ci95": [None if end is None else 1e3 * end for end in ci]}


def cores(cpu0: dict[str, float], cpu1: dict[str, float], window: float) -> dict[str, float]:
    """Cores used [CPU s per s] over ``window`` s between two readings of every process's CPU
    time [s] (``agent-*`` processes summed and averaged, the others each): a process seen at
    only one end is left out; ``all`` is everything's."""
    used = {k: (cpu1[k] - cpu0[k]) / window for k in cpu0.keys() & cpu1.keys()}
    agents = [v for k, v in used.items() if k.startswith("agent-")]
    out = {k: v for k, v in sorted(used.items()) if not k.startswith("agent-")}
    out["agents_total"] = sum(agents)
    out["agent_mean"] = statistics.mean(agents) if agents else math.nan
    out["all"] = sum(used.values())
    return out


def machine_floor(duration: float, period: float = 1e-3) -> dict[str, float]:
    """How late this machine wakes a sleeping thread: a loop that sleeps ``period`` [s] in
    ``select`` for ``duration`` [s] and records every oversleep.

    ``random_wait_p99_ms`` is the 99th percentile of the wait an event arriving at a random
    instant would see before a process that is ready for it runs (the residual of the
    stall it lands in): no latency sampled on this machine can have a p99 below it.
    """
    stalls: list[float] = []
    t0 = last = time.monotonic()
    wakeups = 0
    while last - t0 < duration:
        select.select([], [], [], period)
        now = time.monotonic()
        late = now - last - period
        if late > 0.0:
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
    """The ``q`` quantile of the wait [s] of an event arriving at a uniformly random instant
    of a ``total`` [s] timeline with these stalls: landing in a stall of length L it waits
    the rest of it, so P(wait > x) = Σ max(L - x, 0) / total."""
    s = np.asarray(stalls, dtype=float)

    def exceed(x: float) -> float:
        return float(np.clip(s - x, 0.0, None).sum()) / total

    lo, hi = 0.0, float(s.max()) if s.size else 0.0
    for _ in range(60):  # bisection: exceed is continuous and decreasing
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if exceed(mid) > 1.0 - q else (lo, mid)
    return hi


def start_router(sup: Supervisor, router: str, tmp: Path, runtime: str = "single") -> None:
    """The Zenoh router of a bench, listening on ``router``, its Zenoh threads shaped by
    ``runtime`` (``zenoh.runtime``); returns once it is ready."""
    sup.start(
        "router",
        ["deploy.launch.router", "--listen", router, "--ready-file", str(tmp / "router.ready"),
         "--zenoh-runtime", runtime],
    )
    sup.children["router"].wait_ready(ready_file(tmp / "router.ready"), 20)


def start_cloud(
    sup: Supervisor, tmp: Path, fleet: str, n: int, router: str, durability: str,
    listen: str | None,
) -> None:
    """The cloud of a bench (``n`` rows, its SQLite file in ``tmp``, connected to ``router``,
    serving the access channel on its direct link ``listen`` too when given); returns once it
    is ready."""
    sup.start(
        "cloud",
        [
            "cloud", "--fleet", fleet, "--n", str(n), "--db", str(tmp / "cloud.sqlite"),
            "--connect", router, "--durability", durability,
            *(["--access-listen", listen] if listen else []),
            "--ready-file", str(tmp / "cloud.ready"),
        ],
    )
    sup.children["cloud"].wait_ready(ready_file(tmp / "cloud.ready"), 20)


def await_items(
    q: Any, count: int, procs: dict[str, Any], timeout: float = READY_TIMEOUT_S
) -> list[Any]:
    """``count`` items from ``q`` within ``timeout`` [s]; fails as soon as one of ``procs``
    (multiprocessing processes by name) has died: a process that cannot start must not cost
    the whole timeout."""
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
    """Set ``stop``, give every process ``grace`` seconds to end, kill the ones that do not."""
    stop.set()
    for pr in procs.values():
        pr.join(grace)
        if pr.is_alive():
            pr.kill()
            pr.join(5)
