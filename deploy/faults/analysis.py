"""Pure analysis of recorded runs (no clock, socket or process): errors, recovery, clock
offsets, acknowledged uploads."""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from agent.core.geometry import TWO_PI
from agent.core.row import CloudRow
from deploy.faults.results import FaultResult
from deploy.faults.settings import ACK_MARGIN_S


@dataclass(frozen=True, slots=True)
class AccessInfo:
    """What an ``access`` event announced: the new row's τ [s] and content."""

    t: float
    beta_hat: float | None
    omega: float
    tau_next: float


_ACCESS = re.compile(r"beta_hat=(\S+) omega=(\S+) tau_next=(\S+)( overtaken)?")


def parse_access(t: float, detail: str) -> AccessInfo | None:
    """The access event detail ``beta_hat=B omega=W tau_next=T`` (B may be ``none``), with
    `` overtaken`` appended when the agent found itself past its neighbour (B < 0)."""
    m = _ACCESS.fullmatch(detail)
    if m is None:
        return None
    try:
        bh = None if m.group(1) == "none" else float(m.group(1))
        return AccessInfo(t, bh, float(m.group(2)), float(m.group(3)))
    except ValueError:
        return None


def acked_uploads(
    accesses: Sequence[float],
    retries: Sequence[float],
    ends: Sequence[tuple[float, float]],
    timeout: float,
    rejects: Sequence[float] = (),
    margin: float = ACK_MARGIN_S,
) -> list[tuple[float, float]]:
    """``(tau, acked_by)`` of every upload the agent provably saw acknowledged: its last
    attempt (the access or a retry) stayed open ``timeout + margin`` before the next access, a
    process end ``(lo, hi)`` or a reject.  All times on the agent's clock [s]."""
    acc, ret = sorted(accesses), sorted(retries)
    out = []
    for k, a in enumerate(acc):
        if any(lo < a <= hi for lo, hi in ends):
            continue
        later = [lo for lo, _ in ends if lo >= a]
        if not later:
            continue
        close = min(acc[k + 1] if k + 1 < len(acc) else math.inf, *later)
        if any(a <= r < close for r in rejects):
            continue
        s = max([a, *(r for r in ret if a < r < close)])
        if close - s >= timeout + margin:
            out.append((a, s + timeout))
    return out


def row_problems(
    rows: Mapping[int, CloudRow],
    acked: Mapping[int, Sequence[float]],
    announced: Mapping[int, Sequence[AccessInfo]],
) -> list[tuple[int, str]]:
    """``(agent, why)`` for every row older than its agent's last acknowledged τ, or not
    carrying the announced ω and τ_next (to the printed 4 and 3 decimals)."""
    problems = []
    for i, taus in sorted(acked.items()):
        if not taus:
            continue
        want = max(taus)
        row = rows.get(i)
        if row is None:
            problems.append((i, f"agent {i}: no row, last acknowledged tau {want:.3f}"))
        elif row.tau < want:
            problems.append((i, f"agent {i}: row tau {row.tau:.3f} < acknowledged {want:.3f}"))
    for i, row in sorted(rows.items()):
        info = {a.t: a for a in announced.get(i, ())}.get(row.tau)
        if info is None:
            continue
        if abs(row.omega - info.omega) > 6e-5 or abs(row.tau_next - info.tau_next) > 6e-4:
            why = f"agent {i}: row (omega {row.omega:.4f}, tau_next {row.tau_next:.3f}) differs "
            problems.append(
                (i, why + f"from the announced ({info.omega:.4f}, {info.tau_next:.3f})")
            )
    return problems


Series = Sequence[tuple[float, Sequence[float], Sequence[float]]]
Track = Sequence[tuple[float, float, float, float]]  # (t, x, y, z) [s, m]


def window_errors(
    series: Series, t0: float, t1: float, n: int, q: float = 1.0
) -> tuple[float, float] | None:
    """The ``q``-quantile over samples with t0 <= t <= t1 of each sample's max |dist − D*|
    [m] and max |β − 2π/N| [rad] (``q = 1``: the worst sample)."""
    rows = [(d, b) for t, d, b in worst_errors(series, n) if t0 <= t <= t1]
    if not rows:
        return None
    d, b = np.quantile(np.array(rows), q, axis=0)
    return float(d), float(b)


def in_tolerance(series: Series, n: int, d_star: float, tol: float) -> list[tuple[float, bool]]:
    """(t, formation within ``tol``) per sample."""
    slot = TWO_PI / n
    return [(t, d <= tol * d_star and b <= tol * slot) for t, d, b in worst_errors(series, n)]


def worst_errors(series: Series, n: int) -> list[tuple[float, float, float]]:
    """(t, max |dist − D*| [m], max |β − 2π/N| [rad]) per sample."""
    return [(t, max(map(abs, d)), max(abs(x - TWO_PI / n) for x in b)) for t, d, b in series]


def recovery_time(
    series: Series, t_start: float, t_end: float, n: int, d_star: float, tol: float, window_s=1.0
) -> float:
    """Seconds from ``t_end`` to the first in-tolerance sample after ``t_start`` from which
    every ``window_s`` window has >= 80 % of its samples within ``tol`` (0: never left; NaN:
    not back).  The 80 % lets a 0.1-0.2 s stall of a shared machine pass."""
    flags = [(t, ok) for t, ok in in_tolerance(series, n, d_star, tol) if t >= t_start]
    if not flags:
        return math.nan
    ts = np.array([t for t, _ in flags])
    csum = np.concatenate([[0.0], np.cumsum([float(ok) for _, ok in flags])])
    hi = np.searchsorted(ts, ts + window_s, "right")
    frac = (csum[hi] - csum[np.arange(len(ts))]) / (hi - np.arange(len(ts)))
    good = frac >= 0.8
    k = len(flags)
    while k > 0 and good[k - 1]:
        k -= 1
    while k < len(flags) and not flags[k][1]:
        k += 1
    if k == len(flags) or not good[-1]:
        return math.nan
    return max(0.0, flags[k][0] - t_end)


def angular_rate(
    poses: Sequence[tuple[float, float, float]], target: tuple[float, float], t0: float, t1: float
) -> float:
    """Mean counterclockwise angular speed [rad/s] about ``target`` over [t0, t1] (least
    squares on the unwrapped angle); NaN with fewer than 3 samples."""
    pts = [(t, x, y) for t, x, y in poses if t0 <= t <= t1]
    if len(pts) < 3:
        return math.nan
    ts = np.array([p[0] for p in pts])
    th = np.unwrap(np.arctan2([p[2] - target[1] for p in pts], [p[1] - target[0] for p in pts]))
    return float(np.polyfit(ts, th, 1)[0])


def speeds(track: Track) -> list[tuple[float, float]]:
    """(t, horizontal speed [m/s]) between consecutive samples (t, x, y, z)."""
    pairs = itertools.pairwise(track)
    return [
        (t1, math.hypot(x1 - x0, y1 - y0) / (t1 - t0))
        for (t0, x0, y0, _), (t1, x1, y1, _) in pairs
        if t1 > t0
    ]


def first_still(track: Track, t_from: float, v_tol: float = 0.1) -> float:
    """First time >= t_from at which the horizontal speed is below ``v_tol`` (NaN: never)."""
    return next((t for t, v in speeds(track) if t >= t_from and v < v_tol), math.nan)


def first_below(track: Track, t_from: float, z: float) -> float:
    """First time >= t_from at which the altitude is below ``z`` [m] (NaN: never)."""
    return next((t for t, _, _, zz in track if t >= t_from and zz < z), math.nan)


def estimate_offset(samples: Sequence[tuple[float, float]]) -> float:
    """A sender's clock offset [s] from ``(stamp, arrival)`` pairs: ``stamp − arrival = offset
    − latency``, so the largest difference estimates it, low by the least latency."""
    return max((s - a for s, a in samples), default=math.nan)


def fmt(x: float | None, spec: str = ".2f") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return format(x, spec)


def format_table(rows: Sequence[FaultResult]) -> str:
    """The results as a Markdown table."""
    head = (
        "| fault | run | parameters | outcome | recovery [s] | extra accesses | data lost "
        "| notes |\n|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        extra = "-" if r.extra_accesses is None else f"{r.extra_accesses:+d}"
        cells = [r.fault, r.run, r.parameters, r.outcome, fmt(r.recovery_s), extra]
        cells += [str(r.data_lost), r.notes]
        lines.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
    return "\n".join(lines)
