"""The reference event-driven simulator: the plain core, exact motion, no time step.

Between events an agent turns about its estimate x̂_i at the constant ω_{i,k} ((4) under (8),
(9b)), on and off the circle.  Events at equal times: measurements, accesses, membership, then
scheduling order, so a run is a function of (scenario, seed).  A leaving agent is no longer
simulated and the cloud's ring drops it ``grace`` later; a joining agent is a fresh core let in
at once (docs/MEMBERSHIP.md).  β_i is then taken between consecutive agents in the plane and
judged against 2πm/N_live; waves are counted only in runs without membership events.
"""

import heapq
import math
from dataclasses import dataclass, field, replace

from agent.core.agent import AgentCore
from agent.core.geometry import Vec, angle_ccw, bearing, heading, rot, sub, wrap_2pi
from agent.core.membership import Ring, full_ring
from agent.core.row import CloudRow
from world.sim.metrics import CONVERGENCE_TOL, RunRecord, live, spacing_error, winding_number
from world.sim.scenario import Join, Leave, Scenario

MEASURE, ACCESS, MEMBER, RING = 0, 1, 2, 3
NAN_Y = (math.nan, math.nan)


@dataclass(slots=True)
class Body:
    """The true state of one vehicle: position y at time t0, turning about ``center`` at ω."""

    y0: Vec
    t0: float
    center: Vec | None = None
    omega: float = 0.0

    def at(self, t: float) -> Vec:
        if self.center is None:
            return self.y0
        d = rot(sub(self.y0, self.center), self.omega * (t - self.t0))
        return (self.center[0] + d[0], self.center[1] + d[1])


@dataclass(slots=True)
class Trace:
    """Optional time series: every agent at each event (NaN while out of the plane), N_live
    of the cloud's ring then; access_log rows (t, i, β̂, ω, τ_next)."""

    t: list[float] = field(default_factory=list)
    beta: list[list[float]] = field(default_factory=list)
    pos: list[list[Vec]] = field(default_factory=list)
    accesses: list[tuple[float, int]] = field(default_factory=list)
    access_log: list[tuple[float, int, float, float, float]] = field(default_factory=list)
    n_live: list[int] = field(default_factory=list)


@dataclass(slots=True)
class ReferenceResult:
    """``agents``: the cores at the end (an agent that left and came back: its new core),
    ``retired``: the cores of agents that left; ``ring``: the cloud's ring at the end."""

    record: RunRecord
    agents: list[AgentCore]
    trace: Trace | None
    final_positions: list[Vec]
    retired: list[AgentCore]
    ring: Ring


def true_angles(target: Vec, ys: list[Vec], present: list[bool] | None = None) -> list[float]:
    """β_i(t) = ∠(φ_i, φ_{i%N+1}), eqs. (5)-(6); with ``present``, from agent i to the next
    agent in the plane (by index, wrapping), NaN for an agent out of it."""
    idx = [k for k in range(len(ys)) if present is None or present[k]]
    phis = {k: bearing(target, ys[k]) for k in idx}
    out = [math.nan] * len(ys)
    for a, b in zip(idx, idx[1:] + idx[:1], strict=True):
        out[a] = angle_ccw(phis[a], phis[b])
    return out


class _Run:
    """One run in progress: the agents, their bodies, the cloud and the event heap."""

    def __init__(self, scn: Scenario, trace: bool) -> None:
        p = scn.params
        self.scn, self.n, self.seq, self.tr = scn, p.n, 0, Trace() if trace else None
        self.agents = [AgentCore(i + 1, p) for i in range(p.n)]
        self.bodies = [Body(y, 0.0) for y in scn.initial]
        self.cloud: dict[int, CloudRow] = {}
        self.cloud0: dict[int, CloudRow] = {}  # the cloud before the t = 0 accesses
        self.history: dict[int, list[CloudRow]] = {i + 1: [] for i in range(p.n)}
        self.heap: list[tuple[float, int, int, int, int]] = []
        self.meas_gen = [0] * p.n
        self.first: dict[int, tuple[float, int]] = {}  # winding m -> (t, accesses) first formed
        self.last = [0] * p.n  # each agent's latest access, numbered
        self.hist = [0] * (p.n + 1)  # ascents of ``last`` around the ring since t_c
        self.accesses, self.ascents, self.min_interval = 0, 0, math.inf
        self.ring, self.present, self.full = full_ring(p.n), [True] * p.n, True
        self.acc_gen = [0] * p.n
        self.left_at: dict[int, Vec] = {}  # where each agent out of the plane left it
        self.retired: list[AgentCore] = []

    def push(self, t: float, kind: int, i: int, gen: int = 0) -> None:
        heapq.heappush(self.heap, (t, kind, self.seq, i, gen))
        self.seq += 1

    def positions(self, t: float) -> list[Vec]:
        return [b.at(t) for b in self.bodies]

    def sample(self, t: float) -> list[float]:
        ys = self.positions(t)
        betas = true_angles(self.scn.target, ys, None if self.full else self.present)
        if not self.full:
            ys = [y if p else NAN_Y for y, p in zip(ys, self.present, strict=True)]
        if self.tr is not None:
            self.tr.t.append(t)
            self.tr.beta.append(betas)
            self.tr.pos.append(ys)
            self.tr.n_live.append(self.ring.n)
        return betas

    def moved(self, i: int, t: float) -> None:
        """Agent i's core changed at t: its body turns about the new x̂ at the new ω, and a
        new measurement replaces the one scheduled."""
        b, a = self.bodies[i], self.agents[i]
        b.y0, b.t0, b.center, b.omega = b.at(t), t, a.x_hat, a.omega
        self.meas_gen[i] += 1
        self.push(a.next_measurement_time(), MEASURE, i, self.meas_gen[i])

    def measure(self, i: int, t: float) -> None:
        y = self.bodies[i].at(t)
        self.agents[i].on_measurement(t, y, bearing(self.scn.target, y))
        self.moved(i, t)

    def start(self) -> None:
        """t = 0: every agent measures first (it needs x̂ to move and to write φ̂), then the
        snapshot rows (``scn.t0``), then the first accesses are scheduled in index order."""
        scn = self.scn
        for i in range(self.n):
            self.measure(i, 0.0)
        if scn.t0 == "snapshot":
            beta0 = true_angles(scn.target, self.positions(0.0))
            p = scn.params
            for i, a in enumerate(self.agents):
                row = a.initial_row(0.0, self.bodies[i].at(0.0))
                if scn.t0_omega == "alpha_beta":
                    row = replace(row, omega=p.kappa * (p.alpha + beta0[i]))
                self.cloud[i + 1] = row
                self.history[i + 1].append(row)
        self.cloud0 = dict(self.cloud)
        for i in range(self.n):
            self.push(0.0, ACCESS, i)
        for k, ev in enumerate(scn.membership):
            self.push(ev.t, MEMBER, ev.agent - 1, k)
        self.sample(0.0)

    def download(self, a: AgentCore, t: float) -> CloudRow | None:
        """The neighbour's row as the cloud held it at t - download_age (before the t = 0
        accesses, for a first access at t = 0 with ``first_accesses = "at_once"``)."""
        scn, j = self.scn, a.j
        if scn.first_accesses == "at_once" and t == 0.0 and a.counters.accesses == 0:
            return self.cloud0.get(j)
        age = scn.download_age
        if age == 0.0:
            return self.cloud.get(j)
        rows = self.history[j]
        first = rows[0] if rows and rows[0].tau == 0.0 and scn.t0 == "snapshot" else None
        return next((row for row in reversed(rows) if row.tau <= t - age), first)

    def access(self, i: int, t: float) -> None:
        a = self.agents[i]
        if a.bearing_due_before_access(t):
            self.measure(i, t)  # the bearing first, then the access (ControlParams.fresh_bearing)
        out = a.on_access(t, self.bodies[i].at(t), self.download(a, t))
        self.cloud[a.i] = out.upload
        if self.scn.download_age > 0.0:
            self.history[a.i].append(out.upload)
        self.moved(i, t)
        self.min_interval = min(self.min_interval, out.tau_next - t)
        self.push(out.tau_next, ACCESS, i, self.acc_gen[i])
        self.accesses += 1
        if not self.scn.membership:
            self.count_waves(i)
        self.judge(t, i, self.sample(t))
        if self.tr is not None:
            self.tr.accesses.append((t, i + 1))
            beta_hat = out.beta_hat if out.beta_hat is not None else math.nan
            self.tr.access_log.append((t, i + 1, beta_hat, out.omega, out.tau_next))

    def count_waves(self, k: int) -> None:
        """The ascents of the agents' latest accesses going up the ring: one at the front of
        each wave of accesses (agent k reacts to k + 1, so waves run down the ring)."""
        n, last = self.n, self.last
        self.ascents += 1 - (last[k] > last[(k - 1) % n]) - (last[(k + 1) % n] > last[k])
        last[k] = self.accesses
        self.hist[self.ascents] += 1

    def judge(self, t: float, i: int, betas: list[float]) -> None:
        """The paper's test of t_c for the winding m the ring has now (read from β_i): the
        first access with every |β_i - 2πm/N| <= 1 % of 2πm/N, kept per m (N: the agents in
        the plane)."""
        b_i = betas[i]
        if not self.full:
            betas = live(betas)
        n = len(betas)
        m = round(b_i * n / (2.0 * math.pi))
        target = 2.0 * math.pi * m / n
        tol = CONVERGENCE_TOL * target
        if 0 < m <= n and m not in self.first and all(abs(b - target) <= tol for b in betas):
            self.first[m] = (t, self.accesses)
            self.hist = [0] * (self.n + 1)

    # -- membership ----------------------------------------------------------------------
    def member(self, t: float, k: int) -> None:
        """The scenario's k-th leave or join at t."""
        ev = self.scn.membership[k]
        i = ev.agent - 1
        if isinstance(ev, Leave):
            y = self.bodies[i].at(t)
            self.left_at[i], self.bodies[i] = y, Body(y, t)
            self.present[i], self.full = False, False
            self.meas_gen[i] += 1  # its pending measurement and access are dropped
            self.acc_gen[i] += 1
            self.retired.append(self.agents[i])
            self.push(t + self.scn.grace, RING, i)
        elif isinstance(ev, Join):
            y = self.join_position(t, i, ev)
            self.bodies[i], self.present[i] = Body(y, t), True
            self.full = all(self.present)
            self.agents[i] = AgentCore(ev.agent, self.scn.params)  # a restarted agent
            self.measure(i, t)
            self.set_ring(t, self.ring.with_member(ev.agent))
            self.agents[i].on_membership(t, self.ring)
            self.acc_gen[i] += 1
            self.push(t, ACCESS, i, self.acc_gen[i])
            self.sample(t)

    def join_position(self, t: float, i: int, ev: Join) -> Vec:
        """Where agent i + 1 comes back: ``ev.position``, where it left, or mid-gap."""
        if ev.position is None:
            return self.left_at[i]
        if ev.position != "gap":
            return ev.position
        idx = [k for k, p in enumerate(self.present) if p]
        before = max((k for k in idx if k < i), default=idx[-1])
        after = min((k for k in idx if k > i), default=idx[0])
        x, d = self.scn.target, self.scn.params.d_star
        th0 = heading(sub(self.bodies[before].at(t), x))
        gap = wrap_2pi(heading(sub(self.bodies[after].at(t), x)) - th0)
        th = th0 + 0.5 * gap
        return (x[0] + d * math.cos(th), x[1] + d * math.sin(th))

    def drop(self, t: float, i: int) -> None:
        """The grace after agent i + 1 left is over: the ring drops it, unless it is back."""
        if not self.present[i]:
            self.set_ring(t, self.ring.without(i + 1))
            self.sample(t)

    def set_ring(self, t: float, ring: Ring) -> None:
        """The cloud's ring becomes ``ring``: delivered to every agent in the plane, each
        access rescheduled to the τ_next it returns; t_c is looked for afresh."""
        if ring.version == self.ring.version:
            return
        self.ring, self.first = ring, {}
        for k, a in enumerate(self.agents):
            if self.present[k] and a.ring.version < ring.version:
                self.acc_gen[k] += 1
                self.push(a.on_membership(t, ring), ACCESS, k, self.acc_gen[k])

    def run(self, max_events: int) -> None:
        """Handle the events up to T; one replaced or of an agent that left is dropped."""
        events, horizon = 0, self.scn.horizon
        while self.heap and self.heap[0][0] <= horizon:
            t, kind, _, i, gen = heapq.heappop(self.heap)
            if kind == ACCESS:
                if gen != self.acc_gen[i]:
                    continue
                self.access(i, t)
            elif kind == MEASURE:
                if gen != self.meas_gen[i]:  # a measurement an access has replaced
                    continue
                self.measure(i, t)
                if self.tr is not None:
                    self.sample(t)
            elif kind == MEMBER:
                self.member(t, gen)
            else:
                self.drop(t, i)
            events += 1
            if events > max_events:
                raise RuntimeError(f"more than {max_events} events before t = {horizon}")

    def record(self, seed: int) -> RunRecord:
        scn = self.scn
        final = live(self.sample(scn.horizon))
        m = winding_number(final)
        t_c, before = self.first.get(m, (math.nan, self.accesses))
        cores = self.agents + self.retired
        meas = sum(a.counters.measurements for a in cores)
        binds = sum(a.counters.dwell_binds for a in cores)
        counts = (before, self.accesses - before, meas, binds, self.min_interval)
        err, _ = spacing_error(final)
        m0 = winding_number(true_angles(scn.target, list(scn.initial)))
        waves = self.hist.index(max(self.hist)) if not math.isnan(t_c) else 0
        st = (t_c, *counts, self.accesses + meas, err, m, m0, waves)
        angles = [wrap_2pi(heading(sub(y, scn.target))) for y in scn.initial]
        return RunRecord.from_stats(seed, scn.params.rule, scn.horizon, angles, st)


def simulate(
    scn: Scenario, seed: int = 0, trace: bool = False, max_events: int = 50_000_000
) -> ReferenceResult:
    """Run ``scn`` to its horizon with the plain core; ``seed`` is recorded (the scenario
    already holds the drawn initial conditions)."""
    run = _Run(scn, trace)
    run.start()
    run.run(max_events)
    rec = run.record(seed)
    final = run.positions(scn.horizon)
    return ReferenceResult(rec, run.agents, run.tr, final, run.retired, run.ring)
