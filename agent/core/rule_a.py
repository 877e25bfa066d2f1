"""Rule A, eqs. (21)-(27): the threshold, the bound σ_{i,k}(t), and its first crossing.

Closed forms used (a = κλ, b = λ_ς, c = ‖B_T‖ ‖ς_0‖ with ‖ς_0‖ = √N ς_0):

    ς(t)   = ς_0 e^{-b t}                                                      (23)
    η(t)   = δ (η_0 e^{-a t} + c E(t)),   E(t) = (e^{-b t} - e^{-a t}) / (a - b)    (25)
    μ_j(t) = γ_j η(t) + ς(t)                                                   (24)

and their integrals, so σ is evaluated exactly; no quadrature and no time step.

First crossing (21): let f(t) = σ_{i,k}(t) - ς(t) on t ≥ τ_{i,k}; f(τ_{i,k}) = -ς(τ_{i,k}) < 0.

* Reading "bound": σ is a sum of a term linear in (t - τ_{i,k}) with non-negative slope and an
  integral of the positive μ_j, so σ is non-decreasing while ς is strictly decreasing: f is
  strictly increasing, the crossing is unique, and bracketing + bisection returns it.
* Reading "literal": after τ_{j,h+1} the first term |A + ω_{i,k}(t - τ_{j,h+1})| may first fall
  then rise, so f need not be monotone.  We bound |f'| ≤ L on the search interval and step from
  a point with f < 0 by |f|/L, which cannot jump over a root (Lipschitz stepping); once f ≥ 0 is
  found, bisection on the last step's bracket returns the first crossing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agent.core.graph import ring_constants
from agent.core.params import ControlParams, RuleAParams

_BISECT_ITERS = 200
_NEWTON_ITERS = 100
_NEWTON_TOL = 1e-15
_REL_TOL = 4e-16


@dataclass(frozen=True, slots=True)
class RuleAConstants:
    """Everything Rule A needs, derived once per ring: N is the ring's N_live (``n``, default
    ``p.n``), so that λ, δ, ‖B_T‖, √N and γ are those of the live ring (eq. (27))."""

    kappa: float
    a: float  # κλ
    b: float  # λ_ς
    sigma0: float
    eta0: float
    delta: float
    c: float  # ‖B_T‖ √N ς_0
    gamma: tuple[float, ...]
    literal: bool

    @staticmethod
    def from_params(p: ControlParams, n: int | None = None) -> RuleAConstants:
        ra: RuleAParams = p.rule_a
        n = p.n if n is None else n
        rc = ring_constants(n, p.kappa)
        return RuleAConstants(
            kappa=p.kappa,
            a=p.kappa * rc.lam,
            b=ra.lambda_sigma,
            sigma0=ra.sigma0,
            eta0=ra.eta0,
            delta=rc.delta,
            c=rc.norm_bt * math.sqrt(n) * ra.sigma0,
            gamma=rc.gamma,
            literal=ra.reading == "literal",
        )


def _e(a: float, b: float, t: float) -> float:
    """E(t) = (e^{-bt} - e^{-at})/(a - b), stable as a → b (limit t e^{-at})."""
    d = a - b
    if abs(d * t) < 1e-8:
        return t * math.exp(-0.5 * (a + b) * t)
    return -math.exp(-b * t) * math.expm1(-d * t) / d


def threshold(k: RuleAConstants, t: float) -> float:
    """ς_i(t) = ς_{i,0} e^{-λ_ς t}, eq. (23)."""
    return k.sigma0 * math.exp(-k.b * t)


def eta(k: RuleAConstants, t: float) -> float:
    """η(t), eq. (25), in closed form."""
    return k.delta * (k.eta0 * math.exp(-k.a * t) + k.c * _e(k.a, k.b, t))


def mu(k: RuleAConstants, j: int, t: float) -> float:
    """μ_j(t) = γ_j η(t) + ς_j(t), eq. (24); ``j`` is 1-based."""
    return k.gamma[j - 1] * eta(k, t) + threshold(k, t)


def _int_exp(r: float, p: float, q: float) -> float:
    """∫_p^q e^{-r s} ds."""
    return math.exp(-r * p) * -math.expm1(-r * (q - p)) / r


def int_eta(k: RuleAConstants, p: float, q: float) -> float:
    """∫_p^q η(s) ds in closed form."""
    if q <= p:
        return 0.0
    a, b = k.a, k.b
    d = a - b
    if abs(d) < 1e-9:
        # ∫ s e^{-a s} ds = [-(s/a + 1/a²) e^{-a s}]
        def g(s: float) -> float:
            return -(s / a + 1.0 / (a * a)) * math.exp(-a * s)

        conv = g(q) - g(p)
    else:
        conv = (_int_exp(b, p, q) - _int_exp(a, p, q)) / d
    return k.delta * (k.eta0 * _int_exp(a, p, q) + k.c * conv)


def int_mu(k: RuleAConstants, j: int, p: float, q: float) -> float:
    """∫_p^q μ_j(s) ds."""
    if q <= p:
        return 0.0
    return k.gamma[j - 1] * int_eta(k, p, q) + k.sigma0 * _int_exp(k.b, p, q)


def sigma(
    k: RuleAConstants,
    j: int,
    tau: float,
    omega_i: float,
    omega_j: float,
    tau_j_next: float,
    t: float,
) -> float:
    """σ_{i,k}(t), eq. (22), for t ≥ τ_{i,k} = ``tau``.

    ``tau_j_next`` (τ_{j,h+1}) earlier than ``tau`` means agent j may already have changed its
    speed: both readings then clamp it to ``tau`` (the bound covers [τ_{i,k}, t] only).
    """
    tj = max(tau_j_next, tau)
    if k.literal:
        first = abs(omega_i * (t - tau) - omega_j * (min(t, tj) - tau))
    else:
        first = abs(omega_i - omega_j) * (t - tau)
    return k.kappa * (first + int_mu(k, j, tj, max(t, tj)))


def _lipschitz(k: RuleAConstants, j: int, tau: float, omega_i: float, omega_j: float) -> float:
    """An upper bound of |f'| on [τ, ∞) for f = σ - ς (used by the literal reading)."""
    # η(t) ≤ δ (η_0 + c · max E), max_t E(t) ≤ 1/(e · min(a, b)); ς ≤ ς(τ).
    e_max = 1.0 / (math.e * min(k.a, k.b))
    eta_max = k.delta * (k.eta0 + k.c * e_max)
    mu_max = k.gamma[j - 1] * eta_max + k.sigma0
    return k.kappa * (abs(omega_i) + abs(omega_j) + mu_max) + k.b * threshold(k, tau)


def next_access(
    k: RuleAConstants,
    j: int,
    tau: float,
    omega_i: float,
    omega_j: float,
    tau_j_next: float,
) -> float:
    """τ_{i,k+1} = inf{t > τ_{i,k} : σ_{i,k}(t) ≥ ς_i(t)}, eq. (21): the first crossing."""

    def f(t: float) -> float:
        return sigma(k, j, tau, omega_i, omega_j, tau_j_next, t) - threshold(k, t)

    if k.literal:
        lo, hi = _lipschitz_bracket(f, tau, _lipschitz(k, j, tau, omega_i, omega_j))
        return _bisect(f, lo, hi)

    tj, d = max(tau_j_next, tau), abs(omega_i - omega_j)

    def df(t: float) -> float:  # f' = dσ/dt + λ_ς ς(t) of the "bound" reading
        return k.kappa * (d + mu(k, j, t) if t > tj else d) + k.b * threshold(k, t)

    lo, hi, t0 = monotone_bracket(k, f, j, tau, omega_i, omega_j, tau_j_next)
    return safeguarded_newton(f, df, lo, hi, t0)


def monotone_bracket(  # type: ignore[no-untyped-def]
    k: RuleAConstants, f, j: int, tau: float, omega_i: float, omega_j: float, tau_j_next: float
) -> tuple[float, float, float]:
    """(lo, hi, t0) with f(lo) < 0 ≤ f(hi) for the increasing f of the "bound" reading, and a
    starting point t0 in the bracket for Newton.

    σ's first term alone reaches ς(τ) at τ + ς(τ)/(κ|Δω|), a valid hi.  The bracket is cut at
    τ_{j,h+1} (where ∫μ starts), then probed at τ_{j,h+1} + h, h doubling.
    """
    s0 = threshold(k, tau)
    d = abs(omega_i - omega_j)
    hi = tau + s0 / (k.kappa * d) if d > 0.0 else math.inf
    lo, flo = tau, -s0
    fhi = math.nan
    tj = max(tau_j_next, tau)
    if tau < tj < hi:
        ftj = f(tj)
        if ftj >= 0.0:
            hi, fhi = tj, ftj
        else:
            lo, flo = tj, ftj
    if lo >= tj and tj < hi:
        h = s0 / (k.kappa * mu(k, j, tj))
        while True:
            t = tj + h
            if t >= hi:
                break
            ft = f(t)
            if ft >= 0.0:
                hi, fhi = t, ft
                break
            lo, flo = t, ft
            h *= 2.0
    if not math.isfinite(hi):
        raise ArithmeticError("Rule A threshold never crossed")
    if math.isnan(fhi):
        return lo, hi, 0.5 * (lo + hi)
    t0 = lo + (hi - lo) * (-flo) / (fhi - flo)  # regula falsi point
    return lo, hi, t0 if lo < t0 < hi else 0.5 * (lo + hi)


def safeguarded_newton(f, df, lo: float, hi: float, t0: float) -> float:  # type: ignore[no-untyped-def]
    """Root of an increasing f bracketed by f(lo) < 0 ≤ f(hi): Newton steps, bisections when
    they leave the bracket; returns ``hi``, the first t with f(t) ≥ 0 to round-off."""
    t = t0
    for _ in range(_NEWTON_ITERS):
        tol = _NEWTON_TOL * abs(hi)
        if hi - lo <= 2.0 * tol:
            break
        ft = f(t)
        if ft >= 0.0:
            hi = t
        else:
            lo = t
        tn = t - ft / df(t)
        if abs(tn - t) < tol:  # converged: probe just across the root to close the bracket
            tn = t - tol if ft >= 0.0 else t + tol
        if not (lo < tn < hi):
            tn = 0.5 * (lo + hi)
        t = tn
    return hi


def _lipschitz_bracket(f, tau: float, lip: float) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """Step by |f|/L from τ: no root is skipped; returns the bracket of the first crossing."""
    t = tau
    ft = f(t)
    while True:
        step = -ft / lip
        # the certified step, kept above round-off so that it cannot stall near the root
        nxt = t + max(step, 4.0 * abs(t) * _REL_TOL + 1e-300)
        fn = f(nxt)
        if fn >= 0.0:
            return t, nxt
        t, ft = nxt, fn


def _bisect(f, lo: float, hi: float) -> float:  # type: ignore[no-untyped-def]
    """Bisection to the last representable bracket; returns hi (f(hi) ≥ 0)."""
    for _ in range(_BISECT_ITERS):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if f(mid) >= 0.0:
            hi = mid
        else:
            lo = mid
    return hi
