"""The Section VII-A kernel's source, compiled by numba into one C-callable function.

On the circle x̂_i = x, so an agent is its angle θ_i(t) = θ_i + ω_i (t - t_i) and only accesses
are events (a measurement each time the swept angle passes a multiple of π/2).  The plain core's
arithmetic in angles: β̂ (12), ω (8a), Rule B (28), Rule A (21)-(27) ("bound" reading,
``agent.core.rule_a``'s bracket and Newton), the dwell, ties broken like the reference heap.
``world.sim.native`` compiles and keeps it (docs/REPRODUCTION.md); it allocates nothing and
cannot raise (every array comes from the caller), and its helpers are compiled without Python
or C entry points and without reference counting, which shortens the one compile.
"""

import math

import numba as nb
import numpy as np
from numba import types

from world.sim.layout import LOG_COLUMNS, RULE_B, STATS, TWO_PI, WORK_EXTRA, WORK_PER_AGENT

_NEWTON_ITERS = 100
_NEWTON_TOL = 1e-15

_jit = nb.njit(error_model="numpy", _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)


@_jit
def _wrap(x: float) -> float:
    w = x % TWO_PI  # fmod, then + 2π below 0: exactly the core's wrap_2pi
    if w >= TWO_PI:
        w = 0.0
    return w


@_jit
def _e(a: float, b: float, t: float) -> float:
    d = a - b
    if abs(d * t) < 1e-8:
        return t * math.exp(-0.5 * (a + b) * t)
    return -math.exp(-b * t) * math.expm1(-d * t) / d


@_jit
def _int_exp(r: float, p: float, q: float) -> float:
    return math.exp(-r * p) * -math.expm1(-r * (q - p)) / r


@_jit
def _int_eta(ka, p, q):  # type: ignore[no-untyped-def]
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


@_jit
def _mu(ka, gamma_j, t):  # type: ignore[no-untyped-def]
    a, b, s0, eta0, delta, c = ka[1], ka[2], ka[3], ka[4], ka[5], ka[6]
    eta = delta * (eta0 * math.exp(-a * t) + c * _e(a, b, t))
    return gamma_j * eta + s0 * math.exp(-b * t)


@_jit
def _f(ka, gamma_j, tau, om_i, om_j, tj, t):  # type: ignore[no-untyped-def]
    kappa, b, s0 = ka[0], ka[2], ka[3]
    first = abs(om_i - om_j) * (t - tau)
    q = t if t > tj else tj
    integ = 0.0
    if q > tj:
        integ = gamma_j * _int_eta(ka, tj, q) + s0 * _int_exp(b, tj, q)
    return kappa * (first + integ) - s0 * math.exp(-b * t)


@_jit
def _df(ka, gamma_j, tau, om_i, om_j, tj, t):  # type: ignore[no-untyped-def]
    kappa, b, s0 = ka[0], ka[2], ka[3]
    d = abs(om_i - om_j)
    if t > tj:
        d += _mu(ka, gamma_j, t)
    return kappa * d + b * s0 * math.exp(-b * t)


@_jit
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


@_jit
def _beta(th, om, ti, t, i, n):  # type: ignore[no-untyped-def]
    """β_i(t), eqs. (5)-(6)."""
    ii = (i + 1) % n
    return _wrap((th[ii] + om[ii] * (t - ti[ii])) - (th[i] + om[i] * (t - ti[i])))


@_jit
def _is_formed(th, om, ti, t, n, m):  # type: ignore[no-untyped-def]
    """Whether every β_i(t) is within 1 % of 2πm/N (the paper's test of t_c)."""
    target = TWO_PI * m / n
    for i in range(n):  # noqa: SIM110  (numba compiles no generator in all())
        if abs(_beta(th, om, ti, t, i, n) - target) > 0.01 * target:
            return False
    return True


@_jit
def _winding(th, om, ti, t, n):  # type: ignore[no-untyped-def]
    """m with Σ β_i(t) = 2πm."""
    s = 0.0
    for i in range(n):
        s += _beta(th, om, ti, t, i, n)
    return math.floor(s / TWO_PI + 0.5)


@_jit
def _final(th, om, ti, theta0, first_t, first_k, hist, events, horizon, n, out):  # type: ignore[no-untyped-def]
    """The run's stats (``STATS``) at T into ``out``."""
    m = _winding(th, om, ti, horizon, n)
    target = TWO_PI * m / n
    meas = 0
    err = 0.0
    for i in range(n):
        swept = (th[i] + om[i] * (horizon - ti[i])) - theta0[i]
        meas += math.floor(swept / (0.5 * math.pi)) + 1
        e = abs(_beta(th, om, ti, horizon, i, n) - target)
        if e > err:
            err = e
    formed = 0 < m <= n and not math.isnan(first_t[m])
    before = first_k[m] if formed else float(events)
    out[0] = first_t[m] if formed else math.nan
    out[1] = before
    out[2] = events - before
    out[3] = float(meas)
    out[6] = float(events + meas)
    out[7] = err
    out[8] = float(m)
    waves = 0  # np.argmax(hist): the first of the largest counts
    for a in range(1, hist.shape[0]):
        if hist[a] > hist[waves]:
            waves = a
    out[10] = float(waves) if formed else 0.0


@_jit
def _start(theta0, om0, omega0, w, n):  # type: ignore[no-untyped-def]
    """The scratch ``w`` at t = 0 (its layout: ``KERNEL``)."""
    # loops of single stores, not slice or tuple assignments: a shorter compile
    for i in range(w.shape[0]):
        w[i] = 0.0
    for i in range(10 * n, 11 * n + 1):
        w[i] = math.nan
    for i in range(n):
        w[i] = theta0[i]
        w[2 * n + i] = omega0
        w[4 * n + i] = i
        w[6 * n + i] = theta0[i]
        w[7 * n + i] = om0[i]


@_jit
def _next_agent(nxt, seq, n):  # type: ignore[no-untyped-def]
    """The next to access: earliest time, then earliest scheduling."""
    k = 0
    for i in range(1, n):
        if nxt[i] < nxt[k] or (nxt[i] == nxt[k] and seq[i] < seq[k]):
            k = i
    return k


_I, _F, _P = types.int64, types.float64, types.CPointer(types.float64)
SIGNATURE = _I(_I, _I, _P, _P, _F, _F, _I, _F, _F, _I, _P, _P, _I, _P, _P, _P)
"""The arguments of ``KERNEL``: runs R, N, θ_i(0) [rad] (R x N), ω of the t = 0 rows [rad/s]
(R x N), κ, α, the rule (RULE_A, RULE_B), T [s], the minimum dwell [s], the first accesses at
once (1) or in turn (0), Rule A's 7 constants (``experiment.fast_args``), γ_j (N), log_cap
(accesses kept of run 0), the log (log_cap x LOG_COLUMNS), the scratch (WORK_PER_AGENT N +
WORK_EXTRA), the stats (R x STATS)."""

# NUMBA_DISABLE_JIT=1: the kernel stays the Python it is written in (``native`` calls it with
# ctypes pointers), to debug it or to time the interpreter against the compiled code
_cfunc = (lambda f: f) if nb.config.DISABLE_JIT else nb.cfunc(SIGNATURE, error_model="numpy")


@_cfunc
def KERNEL(
    runs, n, thetas, om0s, kappa, alpha, rule, horizon, dwell, at_once, ka, gamma, log_cap, log,
    work, stats,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """R runs from the t = 0 snapshot whose rows carry ω = ``om0s[r]`` (``at_once``: every first
    access reads it, else each reads the uploads before it); their stats into ``stats``, the
    first ``log_cap`` accesses of run 0 into ``log``.  Returns run 0's number of accesses."""
    # one-dimensional views only (rows by slicing): one carray for numba to compile
    th0s, om0s_ = nb.carray(thetas, (runs * n,)), nb.carray(om0s, (runs * n,))
    ka_, gamma_ = nb.carray(ka, (7,)), nb.carray(gamma, (n,))
    w = nb.carray(work, (WORK_PER_AGENT * n + WORK_EXTRA,))
    outs, log_ = nb.carray(stats, (runs * STATS,)), nb.carray(log, (log_cap * LOG_COLUMNS,))
    # per agent: θ_i at t_i (unwrapped), t_i, ω_i, τ_next, scheduling order, and its row
    # (τ, θ, ω, τ_next), the t = 0 snapshot first; the number of its latest access
    th, ti, om, nxt = w[0:n], w[n : 2 * n], w[2 * n : 3 * n], w[3 * n : 4 * n]
    seq = w[4 * n : 5 * n]
    r_tau, r_th, r_om, r_tn = w[5 * n : 6 * n], w[6 * n : 7 * n], w[7 * n : 8 * n], w[8 * n : 9 * n]
    last = w[9 * n : 10 * n]
    # for each winding m = 0..N: the first time the ring formed and the accesses up to then;
    # the histogram of ascents of ``last`` around the ring since t_c
    first_t, first_k = w[10 * n : 11 * n + 1], w[11 * n + 1 : 12 * n + 2]
    hist = w[12 * n + 2 : 13 * n + 3]
    first = 0
    for r in range(runs):
        theta0, om0 = th0s[r * n : (r + 1) * n], om0s_[r * n : (r + 1) * n]
        log_cap_r = log_cap if r == 0 else 0
        _start(theta0, om0, kappa * alpha, w, n)
        # int64, not Literal[int](0): numba would compile _final for the literal as well
        ascents, binds, min_int, events = 0, 0, math.inf, np.int64(0)
        m0 = _winding(th, om, ti, 0.0, n)
        while True:
            k = _next_agent(nxt, seq, n)
            t = nxt[k]
            if t > horizon:
                break
            j = (k + 1) % n
            th_i = th[k] + om[k] * (t - ti[k])
            if at_once != 0 and events < n:
                beta_hat = _wrap(theta0[j] - th_i)
                om_j, tn_j = om0[j], 0.0
            else:
                beta_hat = _wrap((r_th[j] + r_om[j] * (t - r_tau[j])) - th_i)
                om_j, tn_j = r_om[j], r_tn[j]
            omega = kappa * (alpha + beta_hat)
            if rule == RULE_B:
                tn = t + beta_hat / omega
            else:
                tn = rule_a_next(ka_, gamma_[j], t, omega, om_j, tn_j)
            if tn - t < dwell:
                tn = t + dwell
                binds += 1
            th[k], ti[k], om[k], nxt[k], seq[k] = th_i, t, omega, tn, n + events
            r_tau[k], r_th[k], r_om[k], r_tn[k] = t, th_i, omega, tn
            if tn - t < min_int:
                min_int = tn - t
            if events < log_cap_r:
                e = LOG_COLUMNS * events
                log_[e], log_[e + 1], log_[e + 2], log_[e + 3] = t, k + 1, beta_hat, tn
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
                for a in range(n + 1):
                    hist[a] = 0.0
        out = outs[r * STATS : (r + 1) * STATS]
        _final(th, om, ti, theta0, first_t, first_k, hist, events, horizon, n, out)
        out[4], out[5], out[9] = binds, min_int, m0
        if r == 0:
            first = events
    return first
