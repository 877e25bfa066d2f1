"""Parameters of the controller: gains of (8), the rules' constants, and the policies the paper
leaves open.  The constructors check the invariants the core relies on (``ValueError`` naming
the field); untrusted input is validated by the config loader.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

RuleName = Literal["A", "B", "C"]
Eq22Reading = Literal["bound", "literal"]
TimeoutPolicy = Literal["retry", "skip"]


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} = {value!r}: expected a finite number > 0")


def _non_negative(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} = {value!r}: expected a finite number >= 0")


@dataclass(frozen=True, slots=True)
class RuleAParams:
    """Rule A, eqs. (21)-(27).

    Attributes:
        lambda_sigma: decay rate λ_ς of the threshold ς_i(t) = ς_{i,0} e^{-λ_ς t} [1/s] (23).
        sigma0: ς_{i,0}, the same for every agent (23).
        eta0: η_0 ≥ ‖B_T^T β(0)‖ (26); the paper fixes 2.12 for all its runs.
        reading: how eq. (22) is read.  ``"bound"`` (default): the first term is
            |ω_{i,k} − ω_{j,h}|(t − τ_{i,k}), the error bound the text describes.  ``"literal"``:
            |ω_{i,k}(t − τ_{i,k}) − ω_{j,h}(min{t, τ_{j,h+1}} − τ_{i,k})| as printed, which grows
            after agent j's access and makes the interval shrink with the threshold.
    """

    lambda_sigma: float = 0.68
    sigma0: float = 10.0
    eta0: float = 2.12
    reading: Eq22Reading = "bound"

    def __post_init__(self) -> None:
        _positive("rule_a.lambda_sigma", self.lambda_sigma)
        _positive("rule_a.sigma0", self.sigma0)
        _positive("rule_a.eta0", self.eta0)
        if self.reading not in ("bound", "literal"):
            raise ValueError(f"rule_a.reading = {self.reading!r}: expected 'bound' or 'literal'")


@dataclass(frozen=True, slots=True)
class RuleCParams:
    """Rule C, eqs. (C0)-(C8) of docs/RULES.md (``agent.core.rule_c``).

    Attributes:
        sigma: σ, the relative threshold (C5): the threshold is σ_N M, σ_N = σ √(β*/(α + β*))
            (the square root of Rule B's balanced interval times κ).
        envelope_decay: c_λ, the forgetting rate of the envelope M (C4) in units of κλ,
            λ = 1 - cos(2π/N).
        jump: ρ, the neighbour's assumed sample change at τ_{j,h+1}, in units of σ_N M (C6).
        jump_floor: ρ_0, the same in the dead band, in units of ς_0 (C6).
        deadband: ε, the dead band ς_0 = ε g β*, g = 2 sin(π/N) (C5); 0 disables it.
        min_interval: h_min, the lower bound on τ_{i,k+1} - τ_{i,k} [s] (C8).
        hold_cap: h_cap < 1, the longest hold while converging, κ h ≤ h_cap (C8).
        max_interval: h_max, the longest hold in the dead band [s] (C8).
        noise_band: ν, the dead band is raised to ν σ_N g σ_β for β̂'s noise std σ_β (C5');
            0 keeps it fixed.
        lookahead: ℓ of (C0), η = ℓ η*(N); 0 holds β̂, the paper's (8a).
    """

    sigma: float = 0.59
    envelope_decay: float = 1.8
    jump: float = 1.3
    jump_floor: float = 1.0
    deadband: float = 0.0065
    min_interval: float = 0.28
    hold_cap: float = 0.9
    max_interval: float = 5.0
    noise_band: float = 8.0
    lookahead: float = 1.0

    def __post_init__(self) -> None:
        _positive("rule_c.sigma", self.sigma)
        _non_negative("rule_c.lookahead", self.lookahead)
        _positive("rule_c.envelope_decay", self.envelope_decay)
        _non_negative("rule_c.jump", self.jump)
        _positive("rule_c.jump_floor", self.jump_floor)
        _non_negative("rule_c.deadband", self.deadband)
        _positive("rule_c.min_interval", self.min_interval)
        _positive("rule_c.hold_cap", self.hold_cap)
        if self.hold_cap >= 1.0:
            raise ValueError(f"rule_c.hold_cap = {self.hold_cap!r}: expected a number < 1")
        _positive("rule_c.max_interval", self.max_interval)
        _non_negative("rule_c.noise_band", self.noise_band)
        if self.max_interval < self.min_interval:
            raise ValueError(
                f"rule_c.max_interval = {self.max_interval!r}: expected >= rule_c.min_interval"
                f" = {self.min_interval!r}"
            )


@dataclass(frozen=True, slots=True)
class ControlParams:
    """Everything one agent's core needs.

    Attributes:
        n: the fleet size N, the largest agent id; the live ring (``AgentCore.ring``,
            :mod:`agent.core.membership`) may hold fewer.
        d_star: desired distance D* [m].
        kappa, alpha: gains κ, α of (8a) [1/s], [rad].
        rule: which cloud-access rule schedules τ_{i,k+1}.
        min_dwell: the shortest interval between two accesses of one agent [s]; a shorter one
            (Rule B at β̂ = 0, Rule A's literal reading) is raised to it, counted.  At N = 20
            Rule A's shortest interval (about 0.28 ms) is below the 1 ms default, so the
            default changes Rule A there.
        no_row_retry: with no row of the neighbour yet, access again after this long [s].
        timeout_policy: an unanswered cloud request: ``"retry"`` after ``retry_backoff[k]``
            (k = consecutive failures, last value repeated), or ``"skip"`` to one previous
            interval later.
        retry_backoff: back-off delays for ``"retry"`` [s].
        min_separation: β_min [rad], a safety layer outside the paper (0: off): while
            β̂ < β_min the agent holds (ω = 0), and it accesses again before it could close to
            β_min if its neighbour stopped at its τ_next_j.
        guard_lead: the separation guard plans that access this long [s] early.
        neighbour_hold_delay: a gone neighbour's vehicle stands still from this long [s] after
            the agent learnt it (its radio's watchdog).
        hold_poll: while holding for ``min_separation``, access again after this long [s].
        fresh_bearing: measure the bearing before every cloud access (not the paper), so that
            x̂ (9a) is re-anchored and the row's φ̂ is a measured bearing.
    """

    n: int = 5
    d_star: float = 1.0
    kappa: float = 1.0
    alpha: float = 0.5
    rule: RuleName = "B"
    rule_a: RuleAParams = field(default_factory=RuleAParams)
    rule_c: RuleCParams = field(default_factory=RuleCParams)
    min_dwell: float = 1e-3
    no_row_retry: float = 0.1
    timeout_policy: TimeoutPolicy = "retry"
    retry_backoff: tuple[float, ...] = (0.05, 0.1, 0.2, 0.4, 0.8)
    min_separation: float = 0.0
    neighbour_hold_delay: float = 0.3
    hold_poll: float = 0.2
    guard_lead: float = 0.05
    fresh_bearing: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.n, int) or self.n < 2:
            raise ValueError(f"n = {self.n!r}: expected an integer >= 2")
        _positive("d_star", self.d_star)
        _positive("kappa", self.kappa)
        _positive("alpha", self.alpha)
        if self.rule not in ("A", "B", "C"):
            raise ValueError(f"rule = {self.rule!r}: expected 'A', 'B' or 'C'")
        _non_negative("min_dwell", self.min_dwell)
        _positive("no_row_retry", self.no_row_retry)
        if self.timeout_policy not in ("retry", "skip"):
            raise ValueError(
                f"timeout_policy = {self.timeout_policy!r}: expected 'retry' or 'skip'"
            )
        if not self.retry_backoff:
            raise ValueError("retry_backoff = (): expected at least one delay")
        for k, d in enumerate(self.retry_backoff):
            _positive(f"retry_backoff[{k}]", d)
        _non_negative("min_separation", self.min_separation)
        if self.min_separation >= 2.0 * math.pi / self.n:
            raise ValueError(
                f"min_separation = {self.min_separation!r}: expected < 2π/N = "
                f"{2.0 * math.pi / self.n:.4f} (the formation's own spacing)"
            )
        _non_negative("neighbour_hold_delay", self.neighbour_hold_delay)
        _positive("hold_poll", self.hold_poll)
        _non_negative("guard_lead", self.guard_lead)
        if not isinstance(self.fresh_bearing, bool):
            raise ValueError(f"fresh_bearing = {self.fresh_bearing!r}: expected true or false")

    @property
    def beta_star(self) -> float:
        """2π/N, the angle of the regular polygon of the full ring (``Ring.beta_star``: the
        live ring's)."""
        return 2.0 * math.pi / self.n
