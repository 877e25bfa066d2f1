"""Parameters of the controller: gains of (8), Rule A's constants, and the policies the paper
leaves open (minimum dwell, what to do with no row or no answer).

Every field is plain data; validation of untrusted input happens in the config loader, but the
constructors check the invariants the core relies on and raise ``ValueError`` naming the field.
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
            |ω_{i,k} − ω_{j,h}|(t − τ_{i,k}), the error bound the text describes (agent j's speed
            is ω_{j,h} until τ_{j,h+1}, after which its deviation is covered by the ∫μ_j term).
            ``"literal"``: the first term is |ω_{i,k}(t − τ_{i,k}) − ω_{j,h}(min{t, τ_{j,h+1}} −
            τ_{i,k})| exactly as printed, which grows like ω_{i,k}(t − τ_{j,h+1}) after agent j's
            access and makes the interval shrink with the threshold (see docs/REPRODUCTION.md).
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
    """Rule C, eqs. (C1)-(C8) of docs/RULES.md (``agent.core.rule_c``).

    Defaults were chosen on the Section VII-A setting (N = 5, κ = 1, α = 0.5; seeds 0..99) and
    checked for N = 10, 20 and a 50 ms download age; docs/RULES.md gives the measurements.

    Attributes:
        sigma: σ, the relative threshold (C5).  The threshold is σ_N M with
            σ_N = σ √(κ h_B*), κ h_B* = β*/(α + β*) Rule B's interval at the balanced formation
            (times κ): an agent at the crest of the disagreement accesses about every σ_N/κ
            seconds, agents near a node of it less often.  0.59 (σ_N = 0.50 for N = 5).
        envelope_decay: c_λ, the forgetting rate of the envelope M (C4) in units of κλ,
            λ = 1 - cos(2π/N) (the continuous-time decay rate of the slowest mode).  1.8: M
            forgets faster than the disagreement decays under sampling (≈ 0.6-0.8 κλ), yet
            slowly enough to bridge the nodes of the disagreement wave.
        jump: ρ, how far the neighbour's sample is assumed to move at its next access
            τ_{j,h+1}, in relative thresholds σ_N M (C6).  1.3.
        jump_floor: ρ_0, the same in the dead band, in units of ς_0 (C6).  1.0: a dead-band hold
            ends at most 1/(κ ρ_0) after τ_{j,h+1}, so the agent matches the neighbour's new
            speed at most once it has fully shown in its gap (κ·1/κ = 1).
        deadband: ε, the dead band ς_0 = ε g β* (C5), as a fraction of the local disagreement
            scale g β*, g = 2 sin(π/N).  0.0065: the formation settles within ~0.3 % of 2π/N,
            well inside the 1 % of Section VII-A.  0 disables the dead band (every interval then
            stays ≤ hold_cap/κ: the convergence theorem of docs/RULES.md applies as stated).
        min_interval: h_min, the guaranteed lower bound on τ_{i,k+1} - τ_{i,k} [s] (C8).  0.28.
        hold_cap: h_cap, the longest hold while converging, κ h ≤ h_cap (C8); must be < 1.  0.9.
        max_interval: h_max, the longest hold in the dead band [s] (C8): the worst-case delay
            before an agent sees a disturbance of its neighbour.  5.0.
        noise_band: ν, the dead band is raised to ν σ_N g σ_β when β̂ has a white noise of std
            σ_β (C5'), which the agent infers from its own poses: the rule then enters its dead
            band once the formation error is within about ν noise stds, instead of never.
            8.0.  0 keeps the dead band fixed; on ideal poses (σ_β = 0) it changes nothing.
        lookahead: ℓ of (C0): the agent holds b_i = (β̂ + η b_j)/(1 + η), η = ℓ η*(N), the gap
            its hold reaches after η/κ s at the neighbour's held speed (from the row), instead
            of β̂; η*(N) = ½(√((2 - λ)/λ) - 1) maximises the slowest ring mode's decay rate.
            1.0.  0 holds β̂, the paper's (8a).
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
        n: number of agents N on the ring.
        d_star: desired distance D* [m].
        kappa, alpha: gains κ, α of (8a) [1/s], [rad].
        rule: which cloud-access rule schedules τ_{i,k+1}.
        min_dwell: the shortest interval between two accesses of one agent [s].  Rule B with
            β̂ = 0 asks for a zero interval (and the literal inf of (28) is +∞); Rule A under the
            literal reading of (22) asks for vanishing intervals.  The interval is raised to
            ``min_dwell`` and the core counts how often that binds.
        no_row_retry: with no row of the neighbour in the cloud yet (its first access has not
            happened), the agent keeps its speed and accesses again after this long [s].
        timeout_policy: a cloud request that got no answer: ``"retry"`` after
            ``retry_backoff[k]`` (k = consecutive failures, last value repeated), or
            ``"skip"`` the access and try again one previous interval later.
        retry_backoff: back-off delays for ``"retry"`` [s].
        min_separation: β_min [rad], a safety layer outside the paper (0: off, the paper's
            law): while β̂ < β_min the agent holds (ω = 0), and it accesses again before it
            could close to β_min if its neighbour stopped at its own next access (the row's
            τ_next_j; at once if that has passed, or if it is held or gone).  It keeps a
            follower from flying into a stopped vehicle.
        guard_lead: the separation guard plans that access this long [s] early: the access
            itself is late by the agent's scheduling and the download's round trip.
        neighbour_hold_delay: when the neighbour's process is gone, its vehicle is taken to
            stand still from this long [s] after the agent learnt it (its radio's watchdog
            holds a vehicle 0.3 s after its last command).
        hold_poll: while holding for ``min_separation``, access again after this long [s].
        fresh_bearing: measure the bearing at every cloud access, before it (not the paper,
            which measures only when (13) fires).  Then x̂ (9a) is re-anchored and the row's φ̂
            is the measured bearing φ_i(τ_{i,k}) itself, not an estimate about a still-wrong
            x̂: (12) then compares true bearings.  Off the circle this keeps agents from
            passing their neighbours on the way in (docs/REPRODUCTION.md, "Off the circle the
            ring can wind"); on the circle it changes nothing but the count of measurements.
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
    def neighbour_offset(self) -> int:
        return 1

    def neighbour(self, i: int) -> int:
        """j = i % N + 1: the agent whose row agent i downloads (Remark 1)."""
        return i % self.n + 1

    @property
    def beta_star(self) -> float:
        """2π/N, the angle of the regular polygon."""
        return 2.0 * math.pi / self.n
