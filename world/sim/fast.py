"""The compiled engine for Section VII-A: on the circle x̂_i = x, so an agent is its angle
θ_i(t) = θ_i + ω_i (t - t_i) and only accesses are events (a measurement each time the swept
angle passes a multiple of π/2).  The plain core's arithmetic in angles: β̂ (12), ω (8a), Rule B
(28), Rule A (21)-(27) ("bound" reading, ``agent.core.rule_a``'s bracket and Newton), the dwell,
ties broken like the reference heap; one cached signature per kernel.
"""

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
        conv = -(q / a + 1.0 / (a * a)) * math.exp(-a * q) + (p / a + 1.0 / (a * a)) * math.exp(
            -a * p
        )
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
    lo, flo, fhi = tau, -thr0, math.nan
    if tau < tj < hi:
        ftj = _f(ka, gamma_j, tau, om_i, om_j, tj, tj)
        if ftj >= 0.0:
            hi, fhi = tj, ftj
        else:
            lo, flo = tj, ftj
    if lo >= tj and tj < hi:
        h = thr0 / (kappa * _mu(ka, gamma_j, tj))
        while True:
            t = tj + h
            if t >= hi:
                break
            ft = _f(ka, gamma_j, tau, om_i, om_j, tj, t)
            if ft >= 0.0:
                hi, fhi = t, ft
                break
            lo, flo = t, ft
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


@nb.njit(cache=True, inline="always")
def _beta(th, om, ti, t, i, n):  # type: ignore[no-untyped-def]
    """β_i(t), eqs. (5)-(6)."""
    ii = (i + 1) % n
    return _wrap((th[ii] + om[ii] * (t - ti[ii])) - (th[i] + om[i] * (t - ti[i])))


@nb.njit(cache=True)
def _is_formed(th, om, ti, t, n, m):  # type: ignore[no-untyped-def]
    """Whether every β_i(t) is within 1 % of 2πm/N (the paper's test of t_c)."""
    target = TWO_PI * m / n
    for i in range(n):  # noqa: SIM110  (numba compiles no generator in all())
        if abs(_beta(th, om, ti, t, i, n) - target) > 0.01 * target:
            return False
    return True


@nb.njit(cache=True)
def _winding(th, om, ti, t, n):  # type: ignore[no-untyped-def]
    """m with Σ β_i(t) = 2πm."""
    s = 0.0
    for i in range(n):
        s += _beta(th, om, ti, t, i, n)
    return math.floor(s / TWO_PI + 0.5)


@nb.njit(cache=True)
def run_circle(theta0, om0, kappa, alpha, rule, horizon, min_dwell, at_once, ka, gamma, log_cap):  # type: ignore[no-untyped-def]
    """One run from the t = 0 snapshot whose rows carry ω = ``om0`` (``at_once``: every first
    access reads it, else each reads the uploads before it).  Returns stats[STATS] and the first
    ``log_cap`` accesses as (t, agent, beta_hat, tau_next)."""
    n = theta0.shape[0]
    # per agent: θ_i at t_i (unwrapped), t_i, ω_i, τ_next, scheduling order, and its row
    # (τ, θ, ω, τ_next), the t = 0 snapshot first; the number of its latest access
    th, ti, om, nxt = theta0.copy(), np.zeros(n), np.full(n, kappa * alpha), np.zeros(n)
    seq = np.arange(n)
    r_tau, r_th, r_om, r_tn = np.zeros(n), theta0.copy(), om0.copy(), np.zeros(n)
    last = np.zeros(n)
    log = np.full((log_cap, 4), math.nan)
    # for each winding m = 0..N: the first time the ring formed and the accesses up to then;
    # the histogram of ascents of ``last`` around the ring since t_c
    first_t, first_k, hist = np.full(n + 1, math.nan), np.zeros(n + 1), np.zeros(n + 1)
    ascents, binds, min_int, events = 0, 0, math.inf, 0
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
            log[events] = (t, float(k + 1), beta_hat, tn)
        events += 1
        # waves: the ascents of the agents' latest accesses going up the ring (eq. (12) makes
        # agent k react to k + 1, so a wave runs down the ring and has one ascent at its front)
        ascents += 1 - (last[k] > last[(k - 1) % n]) - (last[(k + 1) % n] > last[k])
        last[k] = events
        hist[ascents] += 1
        mc = math.floor(_beta(th, om, ti, t, k, n) * n / TWO_PI + 0.5)
        if 0 < mc <= n and math.isnan(first_t[mc]) and _is_formed(th, om, ti, t, n, mc):
            first_t[mc] = t
            first_k[mc] = events
            hist[:] = 0.0
    m = _winding(th, om, ti, horizon, n)  # the run's stats (``STATS``) at T
    target = TWO_PI * m / n
    meas = 0
    err = 0.0
    for i in range(n):
        swept = (th[i] + om[i] * (horizon - ti[i])) - theta0[i]
        meas += math.floor(swept / (0.5 * math.pi)) + 1
        err = max(err, abs(_beta(th, om, ti, horizon, i, n) - target))
    formed = 0 < m <= n and not math.isnan(first_t[m])
    t_c = first_t[m] if formed else math.nan
    before = first_k[m] if formed else float(events)
    waves = float(np.argmax(hist)) if formed else 0.0
    stats = (t_c, before, events - before, float(meas), float(binds), min_int)
    return np.array((*stats, float(events + meas), err, float(m), float(m0), waves)), log


def run_many(thetas, om0s, *args):  # type: ignore[no-untyped-def]
    """stats[r, STATS] of the runs from ``thetas[r]`` with snapshot ω ``om0s[r]``; ``args``
    as for ``run_circle``, without ``log_cap``."""
    return np.array([run_circle(th, om, *args, 0)[0] for th, om in zip(thetas, om0s, strict=True)])
