"""One agent's controller as a pure state machine (bring-your-own-I/O, like h11).

Inputs carry their time ``t`` [s, mission time]; the core never reads a clock.  Outputs say what
to do.  The shell (the simulator or a process) owns the clock and the transport:

=====================  ===========================================  ==========================
input                  meaning                                      output
=====================  ===========================================  ==========================
``on_measurement``     a bearing φ_i(t) taken at pose y_i(t)        predicted next measurement
``velocity(y)``        current pose                                 u_i, eq. (8b)
``measurement_due(y)`` current pose                                 bool, trigger (13)
``initial_row``        t = 0 snapshot (before the first access)     the row to upload
``on_access``          the neighbour's row (or ``None``: no row     ``AccessOutcome``: ω, the
                       yet), downloaded at t                        next τ, the row to upload
``on_access_timeout``  the cloud did not answer in time             the time to try again
``on_neighbour``       the neighbour left / came back               the time of the next access
``on_vehicle``         the vehicle stopped / resumed following      the time of the next access
``on_membership``      the cloud's ring (:class:`Ring`) changed     the time of the next access
=====================  ===========================================  ==========================

A late answer is an input with a later ``t``; an older row than one seen (by ``tau``) is
replaced by the newest; a lost answer is ``on_access_timeout``.  The agent keeps its last ω.

Membership (not the paper; docs/MEMBERSHIP.md, "The core's input and the rows' version"): the
agent follows ``ring.neighbour(i)`` with the live ring's constants, its rows carry
``ring.version``, and a row of another ring counts as ``ring_mismatch``, an access without a row.

=====================  ===========================================  ==========================
where agent i stands   what it does at an access                    next access
=====================  ===========================================  ==========================
on a ring of ≥ 2       (12), (8a) and the rule with the ring's      the rule's τ_{i,k+1}
                       constants
off the ring           holds (ω = 0), still uploads its row         t + ``hold_poll``, to
                       (``off_ring``)                               learn when it is let in
alone on the ring      (8a) with nothing to space against: ω = κα   t + ``hold_poll``
=====================  ===========================================  ==========================

Outside the paper, a safety layer (``params.min_separation`` > 0, off by default): the agent
holds while closer than β_min to its neighbour, and a gone neighbour is taken to stand where
its radio holds it (its row frozen with ω_j = 0).

Phases: ``UNMEASURED`` (no target estimate yet: no velocity, no access) -> ``RUNNING``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from agent.core.access import AccessContext, AccessRule
from agent.core.estimates import (
    angle_estimate,
    angular_speed,
    bearing_estimate,
    target_estimate,
    velocity,
)
from agent.core.geometry import TWO_PI, Vec, heading, rot, wrap_pi
from agent.core.membership import Ring, full_ring
from agent.core.noise import PoseNoise
from agent.core.params import ControlParams
from agent.core.row import CloudRow
from agent.core.rules import make_rule

HALF_PI = 0.5 * math.pi
_NO_RING = Ring(0, ())  # AgentCore.ring's default: replaced by full_ring(params.n)


class Phase(Enum):
    UNMEASURED = "unmeasured"
    RUNNING = "running"


class CoreError(RuntimeError):
    """The shell drove the core illegally (time went backwards, access before measuring)."""


@dataclass(frozen=True, slots=True)
class AccessOutcome:
    """What an access decided.

    Attributes:
        t: τ_{i,k} [s].
        beta_hat: β̂_{i,k} [rad], ``None`` if the neighbour had no row yet.
        omega: ω_{i,k} applied from now on [rad/s].
        tau_next: τ_{i,k+1} [s] (after the minimum dwell).
        upload: the quadruple to write to the cloud (Table I).
        dwell_bound: the rule asked for an interval shorter than ``min_dwell``.
        stale_row: the downloaded row was older than one seen before; the newer one was used.
        held: the separation guard holds the agent (β̂ < β_min, ω = 0), or it is off the ring.
        overtaken: the agent found itself past its neighbour (β̂ < 0, :meth:`_unwrap`).
    """

    t: float
    beta_hat: float | None
    omega: float
    tau_next: float
    upload: CloudRow
    dwell_bound: bool = False
    stale_row: bool = False
    held: bool = False
    overtaken: bool = False


@dataclass(slots=True)
class AgentCounters:
    measurements: int = 0
    accesses: int = 0
    dwell_binds: int = 0
    no_row: int = 0
    timeouts: int = 0
    stale_rows: int = 0
    separation_holds: int = 0
    neighbour_left: int = 0
    overtaken: int = 0
    ring_mismatch: int = 0  # rows refused: another ring's version, or not the neighbour's
    ring_changes: int = 0
    off_ring: int = 0  # accesses made while off the ring


@dataclass(slots=True)
class AgentCore:
    """The controller of agent ``i`` (1-based) on ``ring`` (default: all ``params.n`` agents,
    version 0, the paper's fixed ring)."""

    i: int
    params: ControlParams
    rule: AccessRule = field(init=False)
    phase: Phase = Phase.UNMEASURED
    x_hat: Vec = (math.nan, math.nan)
    t_meas: float = math.nan
    phi_meas: Vec = (math.nan, math.nan)
    omega: float = 0.0
    beta_hat: float = math.nan
    tau: float = math.nan
    tau_next: float = 0.0
    last_interval: float = math.nan
    neighbour_row: CloudRow | None = None
    neighbour_gone: bool = False
    vehicle_held: bool = False
    _t_left: float = math.inf
    _t_stopped: float = math.inf  # when a gone neighbour's vehicle stood still
    failures: int = 0
    counters: AgentCounters = field(default_factory=AgentCounters)
    pose_noise: PoseNoise = field(default_factory=PoseNoise)
    _swept: float = 0.0  # angle swept about x̂ since t_meas, up to _t_change
    _t_change: float = 0.0
    _t_last: float = -math.inf
    _travel: float = 0.0  # angle the poses swept about x̂ [rad], unwrapped (safety layer)
    _heading: float = math.nan  # heading of φ̂ at the last pose tracked
    _base: tuple[float, float, float] | None = None  # (τ, β̂, travel) of the last access with a row
    _past_since: float = math.inf  # since when β̂ has been unwrapped below 0
    ring: Ring = _NO_RING  # by default the full ring of params.n, set in __post_init__
    _j: int = 0  # the neighbour on ``ring`` (see :attr:`j`)

    def __post_init__(self) -> None:
        if not 1 <= self.i <= self.params.n:
            raise ValueError(f"agent = {self.i}: expected 1..{self.params.n}")
        if not self.ring.members:
            self.ring = full_ring(self.params.n)
        self._check_ring(self.ring)
        self._j = self._neighbour_on(self.ring)
        self.rule = make_rule(self.params, self.ring if self._spaced else None)
        self.omega = angular_speed(self.params.kappa, self.params.alpha, 0.0)

    @property
    def j(self) -> int:
        """The agent whose row agent i downloads: ``ring.neighbour(i)``; off the ring, the one
        it would follow if let in."""
        return self._j

    def _neighbour_on(self, ring: Ring) -> int:
        return ring.with_member(self.i).neighbour(self.i)

    @property
    def on_ring(self) -> bool:
        return self.i in self.ring

    @property
    def _spaced(self) -> bool:
        """On a ring of at least 2: there is a neighbour to space against."""
        return self.i in self.ring and self.ring.n >= 2

    def _check_ring(self, ring: Ring) -> None:
        if ring.members and ring.members[-1] > self.params.n:
            raise ValueError(f"ring.members = {ring.members}: expected ids in 1..{self.params.n}")

    # -- time ----------------------------------------------------------------------------
    def _advance(self, t: float) -> None:
        if not math.isfinite(t):
            raise CoreError(f"agent {self.i}: input time {t!r} is not finite")
        if t < self._t_last:
            raise CoreError(f"agent {self.i}: time went backwards ({t} < {self._t_last})")
        self._t_last = t

    def _set_omega(self, t: float, omega: float) -> None:
        self._swept += self.omega * (t - self._t_change)
        self._t_change = t
        self.omega = omega

    # -- poses -------------------------------------------------------------------------
    def on_pose(self, t: float, y: Vec) -> None:
        """A raw pose y_i(t) [m]: only its noise is learnt, for Rule C's dead band (C5')."""
        self.pose_noise.add(t, y)

    @property
    def beta_noise(self) -> float:
        """σ_β ≈ √2 σ_y / D* [rad]: β̂'s white noise, the neighbour's pose noise taken alike."""
        return math.sqrt(2.0) * self.pose_noise.std / self.params.d_star

    # -- measurements: (9) and (13) -----------------------------------------------------
    def on_measurement(self, t: float, y: Vec, phi: Vec) -> float:
        """A bearing φ_i(t_{i,k}) at pose y_i(t_{i,k}); returns the next measurement time by
        (13) under the ideal kinematics (4)."""
        self._advance(t)
        self._track(y)
        self.x_hat = target_estimate(y, phi, self.params.d_star)  # (9a)
        self._heading = math.nan  # the travel goes on about the new x̂ from here
        self._track(y)
        self.t_meas, self.phi_meas = t, phi
        self._swept, self._t_change = 0.0, t
        self.phase = Phase.RUNNING
        self.counters.measurements += 1
        return self.next_measurement_time()

    def next_measurement_time(self) -> float:
        """t_{i,k+1} of (13) if the agent moves exactly by (4), (8) (never while ω = 0)."""
        if self.omega == 0.0:
            return math.inf
        return self._t_change + (HALF_PI - self._swept) / self.omega

    def bearing_due_before_access(self, tau: float) -> bool:
        """Whether the access at ``tau`` first waits for a bearing measured at or after it
        (``params.fresh_bearing``, not the paper)."""
        return self.params.fresh_bearing and not self.t_meas >= tau

    def phi_hat(self, y: Vec) -> Vec:
        """φ̂_i(t) from the current pose, eq. (9b)."""
        self._require_running()
        return bearing_estimate(self.x_hat, y)

    def velocity(self, y: Vec, hold: float = 0.0, lead: float = 0.0) -> Vec:
        """u_i(t) for the current pose, eq. (8b) [m/s, world frame].

        ``hold`` > 0 [s]: the command is held that long; then the velocity along the chord of
        the arc about x̂ that (4) under (8b) flies in that time (the tangent would spiral out
        by √(1 + (ωT)²) per hold).  ``lead`` > 0 [s]: the vehicle's first-order velocity lag τ;
        commanding u + τ du/dt, du/dt = ω rot(u, π/2) from (10), cancels its (1 + iωτ)⁻¹.
        """
        self._track(y)
        u = velocity(self.params.d_star, self.omega, self.phi_hat(y))
        r = (y[0] - self.x_hat[0], y[1] - self.x_hat[1])
        rate = self.params.d_star * self.omega / math.hypot(r[0], r[1])
        if hold > 0.0:
            end = rot(r, rate * hold)
            u = ((end[0] - r[0]) / hold, (end[1] - r[1]) / hold)
        if lead > 0.0:
            k = lead * rate
            u = (u[0] - k * u[1], u[1] + k * u[0])
        return u

    def measurement_due(self, y: Vec) -> bool:
        """Trigger (13) on the actual pose: φ̂_i has turned by π/2 counterclockwise since the
        last measurement (signed in (-π, π], so a step backwards is not 2π - ε)."""
        self._track(y)
        swept = wrap_pi(heading(self.phi_hat(y)) - heading(self.phi_meas))
        return swept >= HALF_PI

    # -- cloud: (8a), (12), rules -------------------------------------------------------
    def initial_row(self, t: float, y: Vec) -> CloudRow:
        """The t = 0 row, before the first access; τ_next = t: "my speed may change now"."""
        self._advance(t)
        return CloudRow(self.i, t, self.phi_hat(y), self.omega, t, self.ring.version)

    def on_access(self, t: float, y: Vec, row: CloudRow | None) -> AccessOutcome:
        """An access at τ_{i,k} = t with the downloaded neighbour row (``None``: no row yet)."""
        self._advance(t)
        self._require_running()
        self._track(y)
        phi_hat = self.phi_hat(y)
        self.failures = 0
        self.counters.accesses += 1
        if not self._spaced:
            return self._access_unspaced(t, phi_hat)
        stale = False
        before = self._prediction_base()
        if row is not None and (row.ring != self.ring.version or row.agent != self.j):
            self.counters.ring_mismatch += 1  # another ring's row: as if there were none
            row = None
        if row is not None:
            known = self.neighbour_row
            if known is not None and row.tau < known.tau:
                stale = True
                self.counters.stale_rows += 1
                row = known
            self.neighbour_row = row
            if self.neighbour_gone and row.tau > self._t_left:
                self.neighbour_gone = False  # a row written after it left: it is back
            row = self._held_view(row)
        overtaken = False
        if row is None:
            self.counters.no_row += 1
            beta_hat = None
            tau_next = t + self.params.no_row_retry
            bound = False
        else:
            p = self.params
            guarded = p.min_separation > 0.0  # the separation guard (not the paper)
            beta_hat = angle_estimate(phi_hat, row, t)  # (12)
            if guarded:
                beta_hat = self._unwrap(t, beta_hat, before)
                overtaken = beta_hat < 0.0
                self.counters.overtaken += overtaken
            held_gap = self.rule.held_gap(beta_hat, row.omega)  # β̂, or Rule C's (C0)
            omega = angular_speed(p.kappa, p.alpha, held_gap)  # (8a)
            horizon = self._safe_horizon(t, beta_hat, omega, row) if guarded else math.inf
            # hold below β_min, or when the gap could close to it within two guard leads
            guard = beta_hat < p.min_separation or horizon < 2.0 * p.guard_lead
            held = guard or self.vehicle_held
            self._set_omega(t, 0.0 if held else omega)
            if held:
                self.counters.separation_holds += guard
                tau_next = t + p.hold_poll
            else:
                ctx = AccessContext(self.i, self.j, t, omega, beta_hat, row, self.beta_noise)
                tau_next = min(self.rule.next_access(ctx), t + horizon - p.guard_lead)
            bound = tau_next - t < p.min_dwell
            if bound:
                tau_next = t + p.min_dwell
                self.counters.dwell_binds += 1
            self.beta_hat = beta_hat
            self._base = (t, beta_hat, self._travel)
        if tau_next <= t:
            raise CoreError(f"agent {self.i}: zero access interval at t = {t} (min_dwell = 0)")
        self.last_interval = tau_next - t
        self.tau, self.tau_next = t, tau_next
        upload = CloudRow(self.i, t, phi_hat, self.omega, tau_next, self.ring.version)
        held = row is not None and self.omega == 0.0
        return AccessOutcome(
            t, beta_hat, self.omega, tau_next, upload, bound, stale, held, overtaken
        )

    def _access_unspaced(self, t: float, phi_hat: Vec) -> AccessOutcome:
        """An access off the ring (hold, ω = 0) or alone on it (ω = κα): no row is read; the
        agent comes back every ``hold_poll`` to learn of the next ring."""
        p = self.params
        off = not self.on_ring
        self.counters.off_ring += off
        self._set_omega(t, 0.0 if off else angular_speed(p.kappa, p.alpha, 0.0))
        tau_next = t + p.hold_poll
        self.last_interval = p.hold_poll
        self.tau, self.tau_next = t, tau_next
        upload = CloudRow(self.i, t, phi_hat, self.omega, tau_next, self.ring.version)
        return AccessOutcome(t, None, self.omega, tau_next, upload, held=off)

    def on_membership(self, t: float, ring: Ring) -> float:
        """The cloud's ring at ``t``; returns τ_next.  A ring not newer than the one held is
        ignored.  A newer one rebuilds the rule for the live ring; if the neighbour changed,
        what was known of the old one is dropped; a RUNNING agent accesses at once (τ_next = t)
        so that rows of the new version appear quickly."""
        self._advance(t)
        if ring.version <= self.ring.version:
            return self.tau_next
        self._check_ring(ring)
        j_old = self.j
        self.ring, self._j = ring, self._neighbour_on(ring)
        self.counters.ring_changes += 1
        if self._spaced:
            self.rule = make_rule(self.params, ring)
        if self.j != j_old:
            self.neighbour_row, self._base = None, None
            self.neighbour_gone, self._t_left, self._t_stopped = False, math.inf, math.inf
            self._past_since = math.inf
        if self.phase is Phase.RUNNING:
            self.tau_next = t
        return self.tau_next

    def on_access_timeout(self, t: float) -> float:
        """The cloud did not answer the access started before ``t``: keep ω, pick a new time."""
        self._advance(t)
        self.counters.timeouts += 1
        self.failures += 1
        p = self.params
        if p.timeout_policy == "retry":
            delay = p.retry_backoff[min(self.failures - 1, len(p.retry_backoff) - 1)]
        else:
            interval = self.last_interval if math.isfinite(self.last_interval) else 0.0
            delay = max(interval, p.retry_backoff[0])
        self.tau_next = t + delay
        return self.tau_next

    def on_neighbour(self, t: float, alive: bool, stopped_at: float | None = None) -> float:
        """The neighbour left (its process is gone or its vehicle gets no commands) or came
        back; returns τ_next.  With the separation guard, a departure freezes its row where its
        vehicle stands (extrapolated to ``stopped_at``, else ``t + neighbour_hold_delay``) and
        brings the access forward to now; only a row written after it left replaces that row.
        """
        self._advance(t)
        if alive:
            return self.tau_next
        self.counters.neighbour_left += 1
        self.neighbour_gone, self._t_left = True, t
        self._t_stopped = t + self.params.neighbour_hold_delay if stopped_at is None else stopped_at
        if self.params.min_separation > 0.0 and self.phase is Phase.RUNNING:
            self.tau_next = min(self.tau_next, t)
        return self.tau_next

    def on_vehicle(self, t: float, following: bool) -> float:
        """The vehicle stopped following the commands or follows them again; returns τ_next.
        While it does not follow, the rows say ω = 0; either change is uploaded at once."""
        self._advance(t)
        if following == (not self.vehicle_held):
            return self.tau_next
        self.vehicle_held = not following
        if self.phase is Phase.RUNNING:
            self.tau_next = min(self.tau_next, t)
        return self.tau_next

    def _safe_horizon(self, t: float, beta_hat: float, omega: float, row: CloudRow) -> float:
        """How long [s] the agent may fly at ``omega`` before the gap could close to β_min, if
        the neighbour keeps ω_j until its τ_next_j (Table I) and stands still from then on."""
        room = beta_hat - self.params.min_separation
        if room <= 0.0:
            return 0.0
        until = max(row.tau_next - t, 0.0)  # the neighbour keeps ω_j this long
        closing = omega - row.omega  # rate at which the gap shrinks meanwhile
        if closing * until >= room:
            return room / closing  # it closes before the neighbour's access
        return until + (room - closing * until) / omega  # then as if it stood still

    def _track(self, y: Vec) -> None:
        """Add the angle [rad] the pose ``y`` swept about x̂ since the last one, the shorter way
        round (the safety layer only)."""
        if self.params.min_separation <= 0.0 or self.phase is not Phase.RUNNING:
            return
        h = heading(self.phi_hat(y))
        if math.isfinite(self._heading):
            self._travel += wrap_pi(h - self._heading)
        self._heading = h

    def _prediction_base(self) -> tuple[float, float, float, CloudRow] | None:
        """(τ, β̂, own travel since, neighbour row as known) of the last access that had a row."""
        row = self.neighbour_row
        if row is None or self._base is None:
            return None
        row = self._held_view(row)
        tau, beta_hat, travel = self._base
        return tau, beta_hat, self._travel - travel, row

    def _unwrap(
        self, t: float, raw: float, before: tuple[float, float, float, CloudRow] | None
    ) -> float:
        """β̂ unwrapped across an overtaking (the safety layer, not the paper).

        Past its neighbour, (12) reads 2π − ε and (8a) would speed the agent on.  From the last
        access the gap is about g = β̂_prev + ω_j (t − τ_prev) − Δθ_i and at least
        g_lb = β̂_prev + ω_j (min(t, τ_next_j) − τ_prev)⁺ − Δθ_i, Δθ_i the angle its own poses
        swept (:meth:`_track`).  The reading is taken as raw − 2π when g_lb < β_min, raw − 2π is
        nearer g, and the agent is less than a slot 2π/N_live (≤ π/2) past; the guard then holds it.
        After (slot + β_min)/(κα), within which a running neighbour passes, raw is taken again.
        """
        if before is None:
            return raw
        tau_prev, beta_prev, own, row = before
        dt = t - tau_prev
        g_nom = beta_prev + row.omega * dt - own
        g_lb = beta_prev + row.omega * max(min(t, row.tau_next) - tau_prev, 0.0) - own
        past = raw - TWO_PI
        slot = min(TWO_PI / self.ring.n, HALF_PI)
        p = self.params
        if g_lb < p.min_separation and past >= -slot and g_nom - past < raw - g_nom:
            self._past_since = min(self._past_since, t)
            if t - self._past_since <= (slot + p.min_separation) / (p.kappa * p.alpha):
                return past
            return raw
        self._past_since = math.inf
        return raw

    def _held_view(self, row: CloudRow) -> CloudRow:
        """The neighbour's row; with the separation guard, a gone neighbour's extrapolated until
        its radio held it, then still."""
        if not (self.neighbour_gone and self.params.min_separation > 0.0) or row.omega == 0.0:
            return row
        t_held = max(row.tau, self._t_stopped)
        phi = rot(row.phi_hat, row.omega * (t_held - row.tau))
        return CloudRow(row.agent, t_held, phi, 0.0, t_held)

    def _require_running(self) -> None:
        if self.phase is not Phase.RUNNING:
            raise CoreError(f"agent {self.i}: no bearing measured yet")
