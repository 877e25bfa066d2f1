"""The compiled fast path for Section VII-A (agents on the circle), a batch of runs at a time.

On the circle x̂_i = x exactly, so an agent is its polar angle θ_i(t) = θ_i + ω_i (t - t_i),
piecewise linear; the only events that change anything are cloud accesses (measurements are
counted in closed form: one each time the swept angle passes a multiple of π/2).  This module
re-implements, in numba, exactly the arithmetic of the plain core on that special case:

* β̂_{i,k} of (12) from the neighbour's row, in angles instead of unit vectors;
* ω of (8a), Rule B (28), Rule A (21)-(27) with the same bracket and safeguarded Newton as
  ``agent.core.rule_a`` (the "bound" reading; the literal reading runs on the reference path);
* the minimum dwell, the t = 0 snapshot (its rows' ω given, and the first accesses in index
  order or all at once), ties broken by scheduling order like the heap;
* t_c judged against the winding the ring ends in, and the number of access waves.

``tests/sim/test_fast_vs_reference.py`` checks access times and metrics against the reference
simulator to round-off.  The kernels are compiled once per machine (``cache=True``) for one
signature each, and run serially (the 200 runs of the VII-A table take a fraction of a second;
a parallel loop would cost more to compile than it saves).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

TWO_PI = 2.0 * math.pi
RULE_A, RULE_B, RULE_C = 0, 1, 2
STATS = 11
"""Entries of a run's stats: t_c, accesses before t_c, after, measurements, dwell binds,
shortest interval, events, final max |β_i - 2πm/N|, final winding m, initial winding, waves."""
_NEWTON_ITERS = 100
_NEWTON_TOL = 1e-15


@nb.njit(cache=True, inline="always")
def _wrap(x: float) -> float:
    w = x % TWO_PI  # fmod, then + 2π below 0: exactly the core's wrap_2pi
    if w >= TWO_PI:
        w = 0.0
    return w


@nb.njit(cache=True, inline="always")
def _e(a: float, b: float, t: float) -> float:
    d = a - b
    if abs(d * t) < 1e-8:
        return t * math.exp(-0.5 * (a + b) * t)
    return -math.exp(-b * t) * math.expm1(-d * t) / d


@nb.njit(cache=True, inline="always")
def _int_exp(r: float, p: float, q: float) -> float:
    return math.exp(-r * p) * -math.expm1(-r * (q - p)) / r


@nb.njit(cache=True)
def _int_eta(ka: np.ndarray, p: float, q: float) -> float:
    a, b, eta0, delta, c = ka[1], ka[2], ka[4], ka[5], ka[6]
    if q <= p:
        return 0.0
    d = a - b
    if abs(d) < 1e-9:
        gq = -(q / a + 1.0 / (a * a)) * math.exp(-a * q)
        gp = -(p / a + 1.0 / (a * a)) * math.exp(-a * p)
        conv = gq - gp
    else:
        conv = (_int_exp(b, p, q) - _int_exp(a, p, q)) / d
    return delta * (eta0 * _int_exp(a, p, q) + c * conv)


@nb.njit(cache=True)
def _mu(ka: np.ndarray, gamma_j: float, t: float) -> float:
    a, b, s0, eta0, delta, c = ka[1], ka[2], ka[3], ka[4], ka[5], ka[6]
    eta = delta * (eta0 * math.exp(-a * t) + c * _e(a, b, t))
    return gamma_j * eta + s0 * math.exp(-b * t)


@nb.njit(cache=True)
def _f(ka, gamma_j, tau, om_i, om_j, tj, t):  # type: ignore[no-untyped-def]
    kappa, b, s0 = ka[0], ka[2], ka[3]
    first = abs(om_i - om_j) * (t - tau)
    q = t if t > tj else tj
    integ = 0.0
    if q > tj:
        integ = gamma_j * _int_eta(ka, tj, q) + s0 * _int_exp(b, tj, q)
    return kappa * (first + integ) - s0 * math.exp(-b * t)


@nb.njit(cache=True)
def _df(ka, gamma_j, tau, om_i, om_j, tj, t):  # type: ignore[no-untyped-def]
    kappa, b, s0 = ka[0], ka[2], ka[3]
    d = abs(om_i - om_j)
    if t > tj:
        d += _mu(ka, gamma_j, t)
    return kappa * d + b * s0 * math.exp(-b * t)


@nb.njit(cache=True)
def rule_a_next(ka, gamma_j, tau, om_i, om_j, tau_j_next):  # type: ignore[no-untyped-def]
    """Port of agent.core.rule_a.next_access for the "bound" reading."""
    kappa, b, s0 = ka[0], ka[2], ka[3]
    tj = tau_j_next if tau_j_next > tau else tau
    thr0 = s0 * math.exp(-b * tau)
    d = abs(om_i - om_j)
    hi = tau + thr0 / (kappa * d) if d > 0.0 else math.inf
    lo = tau
    flo = -thr0
    fhi = math.nan
    if tau < tj < hi:
        ftj = _f(ka, gamma_j, tau, om_i, om_j, tj, tj)
        if ftj >= 0.0:
            hi = tj
            fhi = ftj
        else:
            lo = tj
            flo = ftj
    if lo >= tj and tj < hi:
        h = thr0 / (kappa * _mu(ka, gamma_j, tj))
        while True:
            t = tj + h
            if t >= hi:
                break
            ft = _f(ka, gamma_j, tau, om_i, om_j, tj, t)
            if ft >= 0.0:
                hi = t
                fhi = ft
                break
            lo = t
            flo = ft
            h *= 2.0
    t = 0.5 * (lo + hi)
    if not math.isnan(fhi):
        t0 = lo + (hi - lo) * (-flo) / (fhi - flo)
        if lo < t0 < hi:
            t = t0
    for _ in range(_NEWTON_ITERS):
        tol = _NEWTON_TOL * abs(hi)
        if hi - lo <= 2.0 * tol:
            break
        ft = _f(ka, gamma_j, tau, om_i, om_j, tj, t)
        if ft >= 0.0:
            hi = t
        else:
            lo = t
        tn = t - ft / _df(ka, gamma_j, tau, om_i, om_j, tj, t)
        if abs(tn - t) < tol:
            tn = t - tol if ft >= 0.0 else t + tol
        if not (lo < tn < hi):
            tn = 0.5 * (lo + hi)
        t = tn
    return hi


@nb.njit(cache=True)
def _is_formed(th, om, ti, t, n, m):  # type: ignore[no-untyped-def]
    """Whether every β_i(t) is within 1 % of 2πm/N (the paper's test of t_c)."""
    target = TWO_PI * m / n
    for i in range(n):
        ii = (i + 1) % n
        bi = _wrap((th[ii] + om[ii] * (t - ti[ii])) - (th[i] + om[i] * (t - ti[i])))
        if abs(bi - target) > 0.01 * target:
            return False
    return True


@nb.njit(cache=True)
def _winding(th, om, ti, t, n):  # type: ignore[no-untyped-def]
    """m with Σ β_i(t) = 2πm."""
    s = 0.0
    for i in range(n):
        ii = (i + 1) % n
        s += _wrap((th[ii] + om[ii] * (t - ti[ii])) - (th[i] + om[i] * (t - ti[i])))
    return math.floor(s / TWO_PI + 0.5)


@nb.njit(cache=True)
def run_circle(theta0, om0, kappa, alpha, rule, horizon, min_dwell, at_once, ka, gamma, log_cap):  # type: ignore[no-untyped-def]
    """One run on the circle from the t = 0 snapshot whose rows carry ω = ``om0``; with
    ``at_once`` every first access reads the snapshot, else each reads the uploads of the
    agents before it.  Returns (stats[STATS], log[log_cap, 4]), stats as in ``STATS`` and the
    first ``log_cap`` accesses as (t, agent, beta_hat, tau_next)."""
    n = theta0.shape[0]
    # per agent: θ_i at t_i (unwrapped), t_i, ω_i, τ_next, scheduling order, and its row
    # (τ, θ, ω, τ_next), the t = 0 snapshot first
    th, ti, om, nxt, seq = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    r_tau, r_th, r_om, r_tn = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    last = np.empty(n)  # the number of each agent's latest access
    for i in range(n):
        th[i], ti[i], om[i], nxt[i], seq[i] = theta0[i], 0.0, kappa * alpha, 0.0, i
        r_tau[i], r_th[i], r_om[i], r_tn[i], last[i] = 0.0, theta0[i], om0[i], 0.0, 0.0
    log = np.empty((log_cap, 4))
    for e in range(log_cap):
        log[e, 0] = log[e, 1] = log[e, 2] = log[e, 3] = math.nan
    first_t = np.empty(n + 1)  # first time the ring formed with winding m, m = 0..N
    first_k = np.empty(n + 1)  # accesses up to then
    hist = np.empty(n + 1)  # ascents of ``last`` around the ring, since t_c
    for m in range(n + 1):
        first_t[m], first_k[m], hist[m] = math.nan, 0.0, 0.0
    ascents = 0
    binds = 0
    min_int = math.inf
    events = 0
    m0 = _winding(th, om, ti, 0.0, n)
    while True:
        # next access: earliest time, then earliest scheduling
        k = 0
        for i in range(1, n):
            if nxt[i] < nxt[k] or (nxt[i] == nxt[k] and seq[i] < seq[k]):
                k = i
        t = nxt[k]
        if t > horizon:
            break
        j = (k + 1) % n
        th_i = th[k] + om[k] * (t - ti[k])
        if at_once and events < n:
            beta_hat = _wrap(theta0[j] - th_i)
            om_j, tn_j = om0[j], 0.0
        else:
            beta_hat = _wrap((r_th[j] + r_om[j] * (t - r_tau[j])) - th_i)
            om_j, tn_j = r_om[j], r_tn[j]
        omega = kappa * (alpha + beta_hat)
        if rule == RULE_B:
            tn = t + beta_hat / omega
        else:
            tn = rule_a_next(ka, gamma[j], t, omega, om_j, tn_j)
        if tn - t < min_dwell:
            tn = t + min_dwell
            binds += 1
        th[k], ti[k], om[k], nxt[k] = th_i, t, omega, tn
        seq[k] = n + events
        r_tau[k], r_th[k], r_om[k], r_tn[k] = t, th_i, omega, tn
        min_int = min(min_int, tn - t)
        if events < log_cap:
            log[events, 0] = t
            log[events, 1] = k + 1
            log[events, 2] = beta_hat
            log[events, 3] = tn
        events += 1
        # waves: the ascents of the agents' latest accesses going up the ring (eq. (12) makes
        # agent k react to k + 1, so a wave runs down the ring and has one ascent at its front)
        ascents += 1 - (last[k] > last[(k - 1) % n]) - (last[(k + 1) % n] > last[k])
        last[k] = events
        hist[ascents] += 1
        mc = math.floor(_wrap(th[j] + om[j] * (t - ti[j]) - th_i) * n / TWO_PI + 0.5)
        if 0 < mc <= n and math.isnan(first_t[mc]) and _is_formed(th, om, ti, t, n, mc):
            first_t[mc] = t
            first_k[mc] = events
            for w in range(n + 1):
                hist[w] = 0.0
    counts = (float(binds), min_int, float(events))  # floats: one signature of _stats
    return _stats(th, om, ti, theta0, horizon, first_t, first_k, hist, m0, counts), log


@nb.njit(cache=True)
def _stats(th, om, ti, theta0, horizon, first_t, first_k, hist, m0, counts):  # type: ignore[no-untyped-def]
    """The run's stats (``STATS``) at T; ``counts`` = (dwell binds, shortest interval,
    accesses)."""
    binds, min_int, events = counts
    n = th.shape[0]
    meas = 0
    m = _winding(th, om, ti, horizon, n)
    target = TWO_PI * m / n
    err = 0.0
    for i in range(n):
        swept = (th[i] + om[i] * (horizon - ti[i])) - theta0[i]
        meas += math.floor(swept / (0.5 * math.pi)) + 1
        ii = (i + 1) % n
        bi = _wrap((th[ii] + om[ii] * (horizon - ti[ii])) - (th[i] + om[i] * (horizon - ti[i])))
        err = max(err, abs(bi - target))
    st = np.empty(STATS)
    before = first_k[m] if 0 < m <= n and not math.isnan(first_t[m]) else events
    st[0] = first_t[m] if 0 < m <= n else math.nan
    st[1] = before
    st[2] = events - before
    st[3] = meas
    st[4] = binds
    st[5] = min_int
    st[6] = events + meas
    st[7] = err
    st[8] = m
    st[9] = m0
    waves = 0
    for w in range(n + 1):
        if hist[w] > hist[waves]:
            waves = w
    st[10] = waves if not math.isnan(st[0]) else 0
    return st


@nb.njit(cache=True)
def run_many(thetas, om0s, kappa, alpha, rule, horizon, min_dwell, at_once, ka, gamma):  # type: ignore[no-untyped-def]
    """``thetas[r]`` = initial angles of run r, ``om0s[r]`` its snapshot rows' ω; returns
    stats[r, STATS] (see ``run_circle``)."""
    runs = thetas.shape[0]
    out = np.empty((runs, STATS))
    for r in range(runs):
        st, _ = run_circle(  # np.int64(0): the signature Python calls, not a literal 0
            thetas[r], om0s[r], kappa, alpha, rule, horizon, min_dwell, at_once, ka, gamma,
            np.int64(0),
        )
        for c in range(STATS):
            out[r, c] = st[c]
    return out
