"""Rule C: a self-triggered cloud-access rule with a relative, locally normalised threshold,
holding the gap the coming hold will reach rather than the one it starts from.

Equation numbers (C0)-(C8) are those of docs/RULES.md, which also gives the convergence
argument, the lower bound on the intervals and the measurements.  At its access τ = τ_{i,k}
agent i knows β̂ = β̂_{i,k} (12) and the neighbour's row (τ_{j,h}, φ̂_j, ω_{j,h}, τ_{j,h+1});
the rule keeps two numbers of its own past (M, τ_{i,k-1}).

    b_i     = (β̂ + η b_j)/(1 + η),  η = ℓ η*(N),  ω_{i,k} = κ(α + b_i)   the value held (C0)
              (b_i = β̂, the paper's (8a), for ℓ = 0 or a neighbour standing still, ω_{j,h} ≤ 0)
    b_j     = ω_{j,h}/κ - α                       the neighbour's held value, (8a) inverted   (C1)
    d       = b_j - b_i;   the gap drifts at κd   exactly, for t ≤ τ_{j,h+1}                   (C2)
    x       = β̂ - m̂ β*,  m̂ = clip(round(β̂/β*), 1, N-1),  β* = 2π/N,  g = 2 sin(π/N)         (C3)
    M       = max(g|x|, M_prev e^{-c_λ κλ (τ - τ_prev)})      envelope of the local error       (C4)
    ς       = max(σ_N M, ς_0),  σ_N = σ √(β*/(α + β*)),  ς_0 = ε g β*                        (C5)
    ς_0    ← max(ς_0, ν σ_N g σ_β)                 σ_β: the noise of β̂ seen in own poses   (C5')
    J       = ρ σ_N M + ρ_0 ς_0                  the neighbour's sample change at τ_{j,h+1}   (C6)
    E(t)    = κ|d|(t - τ) + κ J (t - τ̄_j)^+,  τ̄_j = max(τ_{j,h+1}, τ);  t* = inf{E(t) ≥ ς} (C7)
    τ_{i,k+1} = τ + min(max(t* - τ, h_min), H),  H = h_cap/κ if σ_N M ≥ ς_0 else h_max       (C8)

λ = 1 - cos(2π/N) is the ring constant of ``agent.core.graph``.  While converging (σ_N M ≥ ς_0)
every interval lies in [h_min, h_cap/κ] with h_cap < 1, which is what the convergence argument
needs; in the dead band (σ_N M < ς_0, the formation is balanced to ~ε) holds may grow to h_max.
The interval is never shorter than h_min: that is the stated lower bound.
"""

from __future__ import annotations

import math

from agent.core.access import AccessContext
from agent.core.graph import ring_constants
from agent.core.params import ControlParams


def lookahead_gain(n: int, ell: float) -> float:
    """η = ℓ η*(N), η*(N) = ½(√((2 - λ)/λ) - 1), λ = 1 - cos(2π/N)  (C0): η* maximises the
    slowest ring mode's decay rate κλ(1 + 2η)/(1 + 2ηλ + 2η²λ)."""
    lam = ring_constants(n).lam
    return ell * 0.5 * (math.sqrt((2.0 - lam) / lam) - 1.0)


def anticipated_gap(
    beta_hat: float, omega_j: float, kappa: float, alpha: float, eta: float
) -> float:
    """(C0): b_i = (β̂ + η b_j)/(1 + η) [rad], b_j = ω_{j,h}/κ - α (C1): the gap after η/κ s
    of the coming hold if both keep their speeds; β̂ for η = 0 or a neighbour standing still."""
    if eta <= 0.0 or omega_j <= 0.0:
        return beta_hat
    b_j = omega_j / kappa - alpha  # (C1)
    return (beta_hat + eta * b_j) / (1.0 + eta)


class RuleC:
    """One agent's Rule C scheduler (pure: no clock, no I/O, no randomness)."""

    name = "C"

    def __init__(self, params: ControlParams, n: int | None = None) -> None:
        """``n``: the ring's N_live (default ``params.n``): β*, g, λ and η are of that ring."""
        rc = params.rule_c
        n, kappa = params.n if n is None else n, params.kappa
        if kappa * rc.min_interval >= rc.hold_cap:
            raise ValueError(
                f"rule_c.min_interval = {rc.min_interval!r}: kappa * min_interval must be "
                f"< rule_c.hold_cap = {rc.hold_cap!r} (kappa = {kappa!r})"
            )
        self._kappa = kappa
        self._alpha = params.alpha
        self._n = n
        self._beta_star = 2.0 * math.pi / n
        self._g = 2.0 * math.sin(math.pi / n)  # |e^{i 2π/N} - 1|                       (C3)
        self._decay = rc.envelope_decay * kappa * ring_constants(n).lam  # c_λ κλ     (C4)
        # σ_N = σ √(β*/(α + β*)), (C5): √ of Rule B's balanced interval κ h_B* = β*/(α + β*)
        self._sigma = rc.sigma * math.sqrt(self._beta_star / (params.alpha + self._beta_star))
        self._floor = rc.deadband * self._g * self._beta_star  # ς_0                   (C5)
        self._noise_gain = rc.noise_band * self._sigma * self._g  # ν σ_N g           (C5')
        self._rho = rc.jump
        self._rho0 = rc.jump_floor
        self._h_min = rc.min_interval
        self._h_conv = rc.hold_cap / kappa
        self._h_max = max(rc.max_interval, rc.min_interval)
        self._eta = lookahead_gain(n, rc.lookahead)  # (C0)
        self._envelope = math.nan  # M_{i,k-1}
        self._tau_prev = math.nan  # τ_{i,k-1}

    @property
    def envelope(self) -> float:
        """M after the last access (NaN before the first one) [rad]."""
        return self._envelope

    def local_error(self, beta_hat: float) -> float:
        """x of (C3): β̂ minus the nearest balanced spacing m̂·2π/N [rad]."""
        bs = self._beta_star
        m = min(max(round(beta_hat / bs), 1), self._n - 1)
        return beta_hat - m * bs

    def held_gap(self, beta_hat: float, omega_j: float) -> float:
        """(C0): the gap held until the next access, from β̂ and the neighbour's ω_{j,h}."""
        return anticipated_gap(beta_hat, omega_j, self._kappa, self._alpha, self._eta)

    def next_access(self, ctx: AccessContext) -> float:
        kappa, tau = self._kappa, ctx.tau
        b_j = ctx.row.omega / kappa - self._alpha  # (C1)
        b_i = ctx.omega / kappa - self._alpha  # the value held: (C0), ω = κ(α + b_i)
        d = b_j - b_i  # (C2): the gap β_i drifts at κ d until τ_{j,h+1}
        now = self._g * abs(self.local_error(ctx.beta_hat))  # (C3)
        if math.isnan(self._envelope):
            m_env = now
        else:
            m_env = max(now, self._envelope * math.exp(-self._decay * (tau - self._tau_prev)))
        self._envelope, self._tau_prev = m_env, tau  # (C4)
        rel = self._sigma * m_env
        floor = max(self._floor, self._noise_gain * ctx.beta_noise)  # (C5')
        threshold = max(rel, floor)  # (C5)
        jump = self._rho * rel + self._rho0 * floor  # (C6)
        t_star = self._first_crossing(
            tau, kappa * abs(d), kappa * jump, ctx.row.tau_next, threshold
        )  # (C7)
        cap = self._h_conv if rel >= floor else self._h_max  # (C8)
        h = min(max(t_star - tau, self._h_min), max(cap, self._h_min))
        return tau + h

    @staticmethod
    def _first_crossing(tau: float, a: float, b: float, tau_j_next: float, s: float) -> float:
        """t* = inf{t ≥ τ : a (t - τ) + b (t - τ̄_j)^+ ≥ s} with τ̄_j = max(τ_{j,h+1}, τ), (C7).

        E is continuous, piecewise linear and non-decreasing, so the crossing has a closed form;
        ``inf`` if E never reaches s (a = b = 0 and s > 0).
        """
        if s <= 0.0:
            return tau
        tj = max(tau_j_next, tau)
        if a * (tj - tau) >= s:  # reached on the exact segment, before τ_{j,h+1}
            return tau + s / a
        slope = a + b
        if slope <= 0.0:
            return math.inf
        return tj + (s - a * (tj - tau)) / slope
