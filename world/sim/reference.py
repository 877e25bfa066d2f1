"""The reference event-driven simulator: the plain core, exact motion, no time step.

Between events each agent moves exactly by (4) under (8): once it has measured, it turns about
its target estimate x̂_i at radius ‖y_i - x̂_i‖ = D* with the piecewise-constant angular speed
ω_{i,k} (eq. (9b) makes ‖u_i‖ = D* ω and u_i ⟂ (x̂_i - y_i)).  So positions, measurement times
(13) and Rule B times (28) have closed forms and Rule A's crossing is found by the core's
first-crossing search.  This holds on and off the circle: Section VII-B needs no integrator.

Events are kept in a heap keyed by (time, priority, sequence): measurements before accesses at
equal times, then the order of scheduling, so a run is a function of (scenario, seed).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

from agent.core.agent import AgentCore
from agent.core.geometry import Vec, angle_ccw, bearing, heading, rot, sub, wrap_2pi
from agent.core.row import CloudRow
from world.sim.metrics import CONVERGENCE_TOL, RunRecord, is_converged, winding_number
from world.sim.scenario import Scenario

MEASURE, ACCESS = 0, 1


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
        r = sub(self.y0, self.center)
        d = rot(r, self.omega * (t - self.t0))
        return (self.center[0] + d[0], self.center[1] + d[1])

    def rebase(self, t: float) -> None:
        self.y0 = self.at(t)
        self.t0 = t


@dataclass(slots=True)
class Trace:
    """Optional time series for figures: one sample of every agent at each event."""

    t: list[float] = field(default_factory=list)
    beta: list[list[float]] = field(default_factory=list)
    pos: list[list[Vec]] = field(default_factory=list)
    accesses: list[tuple[float, int]] = field(default_factory=list)
    measurements: list[tuple[float, int]] = field(default_factory=list)
    access_log: list[tuple[float, int, float, float, float]] = field(default_factory=list)


@dataclass(slots=True)
class ReferenceResult:
    record: RunRecord
    agents: list[AgentCore]
    trace: Trace | None
    final_positions: list[Vec]


def true_angles(target: Vec, ys: list[Vec]) -> list[float]:
    """β_i(t) = ∠(φ_i, φ_{i%N+1}), eqs. (5)-(6)."""
    phis = [bearing(target, y) for y in ys]
    n = len(ys)
    return [angle_ccw(phis[i], phis[(i + 1) % n]) for i in range(n)]


def simulate(
    scn: Scenario, seed: int = 0, trace: bool = False, max_events: int = 50_000_000
) -> ReferenceResult:
    """Run ``scn`` to its horizon with the plain core; ``seed`` is recorded (the scenario
    already holds the drawn initial conditions)."""
    p = scn.params
    n = p.n
    agents = [AgentCore(i + 1, p) for i in range(n)]
    bodies = [Body(y, 0.0) for y in scn.initial]
    cloud: dict[int, CloudRow] = {}
    history: dict[int, list[CloudRow]] = {i + 1: [] for i in range(n)}  # for download_age
    heap: list[tuple[float, int, int, int, int]] = []
    seq = 0
    meas_gen = [0] * n
    tr = Trace() if trace else None

    def push(t: float, kind: int, i: int, gen: int = 0) -> None:
        nonlocal seq
        heapq.heappush(heap, (t, kind, seq, i, gen))
        seq += 1

    def positions(t: float) -> list[Vec]:
        return [b.at(t) for b in bodies]

    def sample(t: float) -> list[float]:
        ys = positions(t)
        betas = true_angles(scn.target, ys)
        if tr is not None:
            tr.t.append(t)
            tr.beta.append(betas)
            tr.pos.append(ys)
        return betas

    def reschedule_measurement(i: int) -> None:
        meas_gen[i] += 1
        push(agents[i].next_measurement_time(), MEASURE, i, meas_gen[i])

    def sync_body(i: int, t: float) -> None:
        b = bodies[i]
        b.rebase(t)
        b.center, b.omega = agents[i].x_hat, agents[i].omega

    def measure(i: int, t: float) -> None:
        y = bodies[i].at(t)
        agents[i].on_measurement(t, y, bearing(scn.target, y))
        sync_body(i, t)
        reschedule_measurement(i)
        if tr is not None:
            tr.measurements.append((t, i + 1))

    # t = 0: every agent measures first (it needs x̂ to move and to write φ̂).
    for i in range(n):
        measure(i, 0.0)
    if scn.t0 == "snapshot":
        for i in range(n):
            cloud[i + 1] = agents[i].initial_row(0.0, bodies[i].at(0.0))
            history[i + 1].append(cloud[i + 1])
    for i in range(n):
        push(0.0, ACCESS, i)

    age = scn.download_age

    def download(j: int, t: float) -> CloudRow | None:
        """The neighbour's row as the cloud held it at t - download_age."""
        if age == 0.0:
            return cloud.get(j)
        rows = history[j]
        for row in reversed(rows):
            if row.tau <= t - age:
                return row
        return rows[0] if rows and rows[0].tau == 0.0 and scn.t0 == "snapshot" else None

    beta0 = true_angles(scn.target, positions(0.0))
    m = winding_number(beta0)
    beta_target = 2.0 * math.pi * m / n
    t_c = math.nan
    before = after = 0
    min_interval = math.inf
    events = 0
    if tr is not None:
        sample(0.0)
    while heap:
        t, kind, _, i, gen = heapq.heappop(heap)
        if t > scn.horizon:
            break
        if kind == MEASURE:
            if gen != meas_gen[i]:
                continue
            measure(i, t)
            events += 1
            if tr is not None:
                sample(t)
            continue
        events += 1
        if events > max_events:
            raise RuntimeError(f"more than {max_events} events before t = {scn.horizon}")
        a = agents[i]
        if a.bearing_due_before_access(t):
            measure(i, t)  # the bearing first, then the access (ControlParams.fresh_bearing)
        out = a.on_access(t, bodies[i].at(t), download(a.j, t))
        cloud[a.i] = out.upload
        if age > 0.0:
            history[a.i].append(out.upload)
        sync_body(i, t)
        reschedule_measurement(i)
        min_interval = min(min_interval, out.tau_next - t)
        push(out.tau_next, ACCESS, i)
        betas = sample(t) if tr is not None else true_angles(scn.target, positions(t))
        if math.isnan(t_c):
            before += 1
            if is_converged(betas, beta_target, CONVERGENCE_TOL):
                t_c = t
        else:
            after += 1
        if tr is not None:
            tr.accesses.append((t, i + 1))
            tr.access_log.append((t, i + 1, out.beta_hat or math.nan, out.omega, out.tau_next))
    final = true_angles(scn.target, positions(scn.horizon))
    if tr is not None:
        sample(scn.horizon)
    rec = RunRecord(
        seed=seed,
        rule=p.rule,
        n=n,
        horizon=scn.horizon,
        initial_angles=tuple(wrap_2pi(heading(sub(y, scn.target))) for y in scn.initial),
        winding=m,
        degenerate=math.gcd(m, n) > 1,
        converged=not math.isnan(t_c),
        t_c=t_c,
        accesses_before=before,
        accesses_after=after,
        measurements=sum(a.counters.measurements for a in agents),
        dwell_binds=sum(a.counters.dwell_binds for a in agents),
        min_interval=min_interval,
        events=before + after + sum(a.counters.measurements for a in agents),
        final_angle_error=max(abs(b - beta_target) for b in final),
    )
    return ReferenceResult(rec, agents, tr, positions(scn.horizon))
