"""Rule C (agent.core.rule_c, docs/RULES.md): closed forms, the lower bound on the intervals,
the Section VII-A targets on a fixed seed set, disturbance detection and determinism."""

from __future__ import annotations

import heapq
import math
from dataclasses import replace

import numpy as np
import pytest

from agent.core.access import AccessContext
from agent.core.agent import AgentCore
from agent.core.geometry import angle_ccw, bearing
from agent.core.graph import ring_constants
from agent.core.params import ControlParams, RuleCParams
from agent.core.row import CloudRow
from agent.core.rule_c import RuleC, anticipated_gap, lookahead_gain
from world.sim.compare import params_for
from world.sim.experiment import Batch, run_batch, scenario_for, summarise
from world.sim.metrics import CONVERGENCE_TOL
from world.sim.reference import simulate
from world.sim.scenario import Scenario, on_circle_angles, positions_from_angles

N, KAPPA, ALPHA = 5, 1.0, 0.5
BETA_STAR = 2.0 * math.pi / N
P = ControlParams(n=N, kappa=KAPPA, alpha=ALPHA, rule="C")
RC = P.rule_c
G = 2.0 * math.sin(math.pi / N)
SIGMA_N = RC.sigma * math.sqrt(BETA_STAR / (ALPHA + BETA_STAR))
FLOOR = RC.deadband * G * BETA_STAR
TARGET = (0.0, 0.0)


def ctx(tau: float, beta_hat: float, b_j: float, tau_j_next: float) -> AccessContext:
    """Agent 1's view at τ: its β̂ and a row of agent 2 whose own β̂ was b_j."""
    omega_j = KAPPA * (ALPHA + b_j)
    row = CloudRow(2, tau - 0.1, (1.0, 0.0), omega_j, tau_j_next)
    return AccessContext(1, 2, tau, KAPPA * (ALPHA + beta_hat), beta_hat, row)


# ---------------------------------------------------------------- the rule alone, eqs. (C1)-(C8)


def _case(x: float, d: float, tj: float) -> float:
    """Expected first interval from the closed form (C3)-(C8), for a first access at τ = 1."""
    m = G * abs(x)
    rel = SIGMA_N * m
    s = max(rel, FLOOR)
    a, b = KAPPA * abs(d), KAPPA * (RC.jump * rel + RC.jump_floor * FLOOR)
    t_star = 1.0 + s / a if a * (tj - 1.0) >= s else tj + (s - a * (tj - 1.0)) / (a + b)
    cap = RC.hold_cap / KAPPA if rel >= FLOOR else RC.max_interval
    return min(max(t_star - 1.0, RC.min_interval), cap)


@pytest.mark.parametrize(
    ("label", "x", "d", "tau_j_next", "expected"),
    [
        # the neighbour keeps its speed past the crossing: t* = τ + ς/(κ|d|), eq. (C7)
        ("exact segment", 0.1, -0.2, 11.0, SIGMA_N * G * 0.1 / 0.2),
        # a large local disagreement would ask for less than h_min: the lower bound binds
        ("lower bound", 0.1, -1.0, 11.0, RC.min_interval),
        # the neighbour changes speed first: the slope grows by κJ after τ_{j,h+1}
        ("after neighbour", 0.1, -0.05, 1.3, _case(0.1, -0.05, 1.3)),
        # converging, tiny drift: the hold is capped at h_cap/κ (κh < 1), eq. (C8)
        ("hold cap", 0.2, -0.001, 11.0, RC.hold_cap / KAPPA),
        # balanced formation (dead band): wait for the neighbour, then 1/(κρ_0)
        ("dead band", 0.0, 0.0, 3.0, 2.0 + 1.0 / (KAPPA * RC.jump_floor)),
        # balanced and the neighbour far away: the heartbeat h_max
        ("heartbeat", 0.0, 0.0, 11.0, RC.max_interval),
    ],
)
def test_first_interval_closed_form(
    label: str, x: float, d: float, tau_j_next: float, expected: float
) -> None:
    beta_hat = BETA_STAR + x
    got = RuleC(P).next_access(ctx(1.0, beta_hat, beta_hat + d, tau_j_next)) - 1.0
    assert got == pytest.approx(expected, rel=1e-12), label
    assert got == pytest.approx(_case(x, d, tau_j_next), rel=1e-12), label


def test_envelope_forgets_at_c_lambda_kappa_lambda() -> None:
    rule = RuleC(P)
    rule.next_access(ctx(1.0, BETA_STAR + 0.3, BETA_STAR, 1.2))
    m0 = rule.envelope
    assert m0 == pytest.approx(G * 0.3)
    rule.next_access(ctx(3.0, BETA_STAR + 0.01, BETA_STAR, 3.2))  # smaller error: M decays
    lam = ring_constants(N).lam
    assert rule.envelope == pytest.approx(m0 * math.exp(-RC.envelope_decay * KAPPA * lam * 2.0))
    rule.next_access(ctx(3.5, BETA_STAR + 0.5, BETA_STAR, 3.7))  # larger error: M jumps to it
    assert rule.envelope == pytest.approx(G * 0.5)


def test_local_error_uses_the_nearest_balanced_spacing() -> None:
    rule = RuleC(P)
    assert rule.local_error(BETA_STAR + 0.1) == pytest.approx(0.1)
    assert rule.local_error(3 * BETA_STAR - 0.2) == pytest.approx(-0.2)  # winding m = 3
    assert rule.local_error(0.05) == pytest.approx(0.05 - BETA_STAR)  # m̂ ≥ 1
    assert rule.local_error(2 * math.pi - 0.01) == pytest.approx(BETA_STAR - 0.01)  # m̂ ≤ N - 1


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"hold_cap": 1.0}, "rule_c.hold_cap"),
        ({"min_interval": 0.0}, "rule_c.min_interval"),
        ({"max_interval": 0.1}, "rule_c.max_interval"),
        ({"sigma": -1.0}, "rule_c.sigma"),
        ({"deadband": math.nan}, "rule_c.deadband"),
        ({"noise_band": -1.0}, "rule_c.noise_band"),
        ({"lookahead": -0.5}, "rule_c.lookahead"),
    ],
)
def test_params_are_validated(kwargs: dict[str, float], fragment: str) -> None:
    with pytest.raises(ValueError, match=fragment):
        RuleCParams(**kwargs)


def test_the_dead_band_rises_above_the_noise_of_beta_hat() -> None:
    """(C5'): x = 0.02 rad is a formation error without noise (a converging hold, capped at
    h_cap/κ), but within the noise when β̂ has σ_β = 0.014 rad (1 cm of pose noise at D* = 1 m):
    then the dead band ν σ_N g σ_β holds the agent until that much correction is due."""
    quiet = RuleC(P).next_access(ctx(1.0, BETA_STAR + 0.02, BETA_STAR - 0.01, 20.0))
    assert quiet - 1.0 == pytest.approx(SIGMA_N * G * 0.02 / (KAPPA * 0.03))  # (C7), 0.39 s
    noisy_ctx = replace(ctx(1.0, BETA_STAR + 0.02, BETA_STAR - 0.01, 20.0), beta_noise=0.014)
    noisy = RuleC(P).next_access(noisy_ctx)
    floor = RC.noise_band * SIGMA_N * G * 0.014
    assert floor > SIGMA_N * G * 0.02 > FLOOR  # inside the raised band, outside the fixed one
    assert noisy - 1.0 == pytest.approx(floor / (KAPPA * 0.03))  # 2.2 s, beyond h_cap/κ
    assert noisy - 1.0 > RC.hold_cap / KAPPA
    # ideal poses (σ_β below ς_0 / (ν σ_N g)) change nothing
    tiny = replace(ctx(1.0, BETA_STAR + 0.02, BETA_STAR - 0.01, 20.0), beta_noise=1e-4)
    assert RuleC(P).next_access(tiny) == quiet


def test_min_interval_must_leave_room_for_the_hold_cap() -> None:
    p = replace(P, kappa=4.0, rule_c=RuleCParams(min_interval=0.3))
    with pytest.raises(ValueError, match="kappa \\* min_interval"):
        RuleC(p)


# ---------------------------------------------------------------- (C0), the lookahead


def _slow_mode_rate(n: int, eta: float) -> float:
    """Decay rate / κ of the slowest ring mode when every agent holds (C0) continuously:
    Re of κ w/(1 + ηw), w = 1 - e^{i2π/N}, computed from the complex number itself."""
    w = 1.0 - complex(math.cos(2 * math.pi / n), math.sin(2 * math.pi / n))
    return (w / (1.0 + eta * w)).real


@pytest.mark.parametrize("n", [5, 10, 20, 50])
def test_lookahead_gain_maximises_the_slowest_modes_rate(n: int) -> None:
    eta = lookahead_gain(n, 1.0)
    best = _slow_mode_rate(n, eta)
    for other in np.linspace(0.0, 4.0 * eta, 81):
        assert _slow_mode_rate(n, float(other)) <= best + 1e-12
    lam = ring_constants(n).lam
    assert _slow_mode_rate(n, 0.0) == pytest.approx(lam)  # η = 0: κλ, the paper's (8a)
    assert best == pytest.approx(lam * (1 + 2 * eta) / (1 + 2 * eta * lam + 2 * eta**2 * lam))
    assert lookahead_gain(n, 0.0) == 0.0 and lookahead_gain(n, 2.0) == 2.0 * eta


def test_anticipated_gap_is_a_convex_combination_with_the_balanced_fixed_point() -> None:
    eta, b_j = 0.8, 1.1
    w_j = KAPPA * (ALPHA + b_j)
    got = anticipated_gap(1.5, w_j, KAPPA, ALPHA, eta)
    assert got == pytest.approx((1.5 + eta * b_j) / (1 + eta))
    assert b_j < got < 1.5
    # where the gap stands after η/κ s if both keep their speeds: β̂ + κ(b_j - b_i) η/κ
    assert got == pytest.approx(1.5 + (b_j - got) * eta)
    w_star = KAPPA * (ALPHA + BETA_STAR)
    assert anticipated_gap(BETA_STAR, w_star, KAPPA, ALPHA, eta) == pytest.approx(BETA_STAR)
    assert anticipated_gap(1.5, w_j, KAPPA, ALPHA, 0.0) == 1.5  # the paper's (8a)
    assert anticipated_gap(1.5, 0.0, KAPPA, ALPHA, eta) == 1.5  # a neighbour standing still


@pytest.mark.parametrize("ell", [0.0, 1.0])
def test_the_core_holds_the_anticipated_gap(ell: float) -> None:
    """Agent 1 at angle 0, its neighbour's row from angle 1.5 rad: ω = κ(α + b_i) with b_i
    from (C0); ℓ = 0 is the paper's ω = κ(α + β̂)."""
    p = replace(P, rule_c=RuleCParams(lookahead=ell))
    core = AgentCore(1, p)
    y = (1.0, 0.0)
    core.on_measurement(0.0, y, bearing(TARGET, y))
    y2 = (math.cos(1.5), math.sin(1.5))
    b_j = 1.1
    row = CloudRow(2, 1.0, bearing(TARGET, y2), KAPPA * (ALPHA + b_j), 3.0)
    out = core.on_access(1.0, y, row)
    assert out.beta_hat == pytest.approx(1.5)
    eta = lookahead_gain(N, ell)
    assert out.omega == pytest.approx(KAPPA * (ALPHA + (1.5 + eta * b_j) / (1 + eta)))
    assert out.upload.omega == out.omega  # the row carries the speed actually flown
    for rule in "AB":  # the paper's rules keep (8a) whatever rule_c says
        other = AgentCore(1, replace(p, rule=rule))
        other.on_measurement(0.0, y, bearing(TARGET, y))
        assert other.on_access(1.0, y, row).omega == pytest.approx(KAPPA * (ALPHA + 1.5))


# ---------------------------------------------------------------- (a) the lower bound, long runs


def _scenario(
    p: ControlParams, seed: int, horizon: float, sort: bool = True, age: float = 0.0
) -> Scenario:
    theta = on_circle_angles(np.random.default_rng(seed), p.n, sort)
    return Scenario(
        p, TARGET, positions_from_angles(TARGET, p.d_star, theta), horizon=horizon, download_age=age
    )


@pytest.mark.parametrize(
    ("sort", "age"),
    [(True, 0.0), (False, 0.0), (True, 0.05), (False, 0.05)],
    ids=["sorted", "unsorted", "sorted-age50ms", "unsorted-age50ms"],
)
def test_every_interval_is_bounded_below_and_above(sort: bool, age: float) -> None:
    for seed in range(4):
        res = simulate(_scenario(P, seed, 200.0, sort, age), seed, trace=True)
        assert res.trace is not None
        intervals = np.array([tn - t for t, _, _, _, tn in res.trace.access_log])
        assert intervals.size > 400
        assert intervals.min() >= RC.min_interval - 1e-9
        assert intervals.max() <= RC.max_interval + 1e-9
        assert res.record.dwell_binds == 0
        assert res.record.converged, (seed, sort, age)


# ---------------------------------------------------------------- (b) the targets, fixed seeds

SEEDS = tuple(range(30))


def _summary(rule: str) -> dict[str, dict[str, float]]:
    return summarise(run_batch(Batch(replace(P, rule=rule), SEEDS, 25.0)))


def test_targets_on_thirty_seeds() -> None:
    a, b, c = _summary("A"), _summary("B"), _summary("C")
    for s in (a, b, c):
        assert s["runs"]["converged"] == len(SEEDS)
    # the targets are 1.3 t_A, B's accesses and 0.6 of B's rate after; the bounds
    # below are tighter, to notice a regression (docs/RULES.md §6 gives the margins)
    assert c["t_c"]["mean"] <= 1.0 * a["t_c"]["mean"]
    assert c["t_c"]["mean"] <= 0.45 * b["t_c"]["mean"]
    assert c["accesses_before"]["mean"] <= 0.75 * b["accesses_before"]["mean"]
    assert c["freq_after_hz"]["mean"] <= 0.55 * b["freq_after_hz"]["mean"]
    assert c["t_c"]["worst"] <= 1.1 * a["t_c"]["worst"]


@pytest.mark.slow
def test_robust_settings_on_thirty_seeds() -> None:
    """50 ms-old downloads (N = 5) and N = 10 (T = 100 s): docs/RULES.md §5 on seeds 0..29."""
    age = {
        r: summarise(run_batch(Batch(replace(P, rule=r), SEEDS, 25.0, download_age=0.05)))
        for r in "ABC"
    }
    for s in age.values():
        assert s["runs"]["converged"] == len(SEEDS)
    a, b, c = age["A"], age["B"], age["C"]
    assert c["t_c"]["mean"] <= 1.3 * a["t_c"]["mean"]
    assert c["accesses_before"]["mean"] <= b["accesses_before"]["mean"]
    assert c["freq_after_hz"]["mean"] <= 0.6 * b["freq_after_hz"]["mean"]


def _large_n(
    n: int, seeds: tuple[int, ...], horizon: float, rule: str, lookahead: float = 1.0
) -> dict[str, dict[str, float]]:
    return summarise(run_batch(Batch(params_for(rule, n, lookahead), seeds, horizon)))


@pytest.mark.slow
@pytest.mark.parametrize(("n", "seeds", "horizon"), [(10, SEEDS, 100.0), (20, SEEDS[:8], 250.0)])
def test_targets_hold_for_ten_and_twenty_agents(
    n: int, seeds: tuple[int, ...], horizon: float
) -> None:
    """docs/RULES.md §5: at N = 10 and 20 Rule C still meets every target against Rules A and B
    on the same seeds (the measured margins on 100 seeds: t_c 0.55 and 0.29 t_A, accesses 0.28
    and 0.11 of B's, rate after 0.25 and 0.23 of B's), and every run converges."""
    a, b, c = (_large_n(n, seeds, horizon, r) for r in "ABC")
    for s in (a, b, c):
        assert s["runs"]["converged"] == len(seeds)
    assert c["t_c"]["mean"] <= 1.3 * a["t_c"]["mean"]
    assert c["t_c"]["worst"] <= 1.3 * a["t_c"]["worst"]
    assert c["accesses_before"]["mean"] <= b["accesses_before"]["mean"]
    assert c["accesses_before"]["worst"] <= b["accesses_before"]["worst"]
    assert c["freq_after_hz"]["mean"] <= 0.6 * b["freq_after_hz"]["mean"]


def test_without_the_lookahead_ten_agents_miss_rule_as_pace() -> None:
    """(R3): a rule that only picks access times, holding β̂ as (8a) does, sits on the periodic
    frontier: at N = 10 it is far slower than 1.3 t_A (1.45 t_A on 100 seeds) at about Rule
    B's accesses; (C0) is what makes the difference (0.55 t_A).  Rule A's mean t_c on these
    seeds is pinned by docs/RULES.md §5 (20.6 s on 100 seeds), so only C runs here."""
    seeds = SEEDS[:10]
    plain, ahead = (_large_n(10, seeds, 100.0, "C", ell) for ell in (0.0, 1.0))
    assert plain["t_c"]["mean"] > 1.3 * 20.0
    assert ahead["t_c"]["mean"] < 0.5 * plain["t_c"]["mean"]
    assert ahead["accesses_before"]["mean"] < 0.5 * plain["accesses_before"]["mean"]


# ---------------------------------------------------------------- (c) disturbances


def run_on_circle(
    p: ControlParams,
    theta0: np.ndarray,
    horizon: float,
    pushes: tuple[tuple[float, int, float], ...] = (),
) -> tuple[list[tuple[float, int, float]], list[list[float]], list[AgentCore]]:
    """The reference simulator's event order on the circle (x̂ = x exactly, so no measurement
    events matter), plus pushes (t, agent index 0-based, Δθ [rad]) applied to the true angle.

    Returns (access log [(t, agent, τ_next)], true angles β at each access, cores)."""
    n = p.n
    th = [float(a) for a in theta0]
    t_ref = [0.0] * n
    cores = [AgentCore(i + 1, p) for i in range(n)]

    def pos(i: int, t: float) -> tuple[float, float]:
        a = th[i] + cores[i].omega * (t - t_ref[i])
        return (math.cos(a), math.sin(a))

    def rebase(i: int, t: float) -> None:
        y = pos(i, t)
        th[i], t_ref[i] = math.atan2(y[1], y[0]), t

    for i in range(n):
        y = pos(i, 0.0)
        cores[i].on_measurement(0.0, y, bearing(TARGET, y))
    cloud = {i + 1: cores[i].initial_row(0.0, pos(i, 0.0)) for i in range(n)}
    heap = [(0.0, i, i) for i in range(n)]
    seq, todo = n, sorted(pushes)
    log: list[tuple[float, int, float]] = []
    betas: list[list[float]] = []
    while heap:
        t, _, i = heapq.heappop(heap)
        if t > horizon:
            break
        while todo and todo[0][0] <= t:
            tp, k, dth = todo.pop(0)
            rebase(k, tp)
            th[k] += dth
        rebase(i, t)
        out = cores[i].on_access(t, pos(i, t), cloud[cores[i].j])
        rebase(i, t)
        cloud[i + 1] = out.upload
        phis = [bearing(TARGET, pos(k, t)) for k in range(n)]
        betas.append([angle_ccw(phis[k], phis[(k + 1) % n]) for k in range(n)])
        log.append((t, i + 1, out.tau_next))
        heapq.heappush(heap, (out.tau_next, seq, i))
        seq += 1
    return log, betas, cores


def _balanced(betas: list[float]) -> bool:
    return all(abs(b - BETA_STAR) <= CONVERGENCE_TOL * BETA_STAR for b in betas)


def test_event_loop_matches_the_reference_simulator() -> None:
    theta = on_circle_angles(np.random.default_rng(3), N)
    ref = simulate(_scenario(P, 3, 30.0), 3, trace=True)
    log, _, _ = run_on_circle(P, theta, 30.0)
    assert ref.trace is not None
    assert [i for _, i, *_ in ref.trace.access_log] == [i for _, i, _ in log]
    assert max(abs(a[0] - b[0]) for a, b in zip(ref.trace.access_log, log, strict=True)) < 1e-6


@pytest.mark.parametrize(("agent", "push"), [(1, 0.3), (3, -0.5), (0, 0.8)])
def test_disturbance_is_detected_and_the_formation_reconverges(agent: int, push: float) -> None:
    t_push, horizon = 40.0, 80.0
    theta = on_circle_angles(np.random.default_rng(0), N)
    log, betas, _ = run_on_circle(P, theta, horizon, ((t_push, agent, push),))
    times = np.array([t for t, _, _ in log])
    before = [k for k, t in enumerate(times) if t_push - 10.0 <= t < t_push]
    assert before and all(_balanced(betas[k]) for k in before)  # converged, in the dead band
    rate_before = len(before) / 10.0
    assert rate_before <= 4.0  # Rule B accesses at ~7 Hz here
    # detection: the pushed agent or the one behind it re-enters the converging regime
    # (κh ≤ h_cap) within one heartbeat h_max of the push
    watchers = {agent + 1, (agent - 1) % N + 1}
    after = [(t, i, tn) for t, i, tn in log if t >= t_push]
    first = next(
        (
            t
            for t, i, tn in after
            if i in watchers
            and tn - t <= RC.hold_cap / KAPPA
            and not _balanced(betas[log.index((t, i, tn))])
        ),
        math.inf,
    )
    assert math.isfinite(first) and first - t_push <= RC.max_interval
    # re-convergence, no agent overtaking another, and the rate falls again
    k_back = next(k for k, t in enumerate(times) if t > first and _balanced(betas[k]))
    assert times[k_back] - t_push <= 15.0
    k_push = next(k for k, t in enumerate(times) if t >= t_push)
    assert min(min(b) for b in betas[k_push:]) >= BETA_STAR - abs(push) - 0.05
    late = [k for k, t in enumerate(times) if horizon - 10.0 <= t]
    assert all(_balanced(betas[k]) for k in late)
    assert len(late) / 10.0 <= 4.0


def test_perturbed_balanced_start_reconverges() -> None:
    """Starting from the balanced formation with one agent pushed (fresh rule memory)."""
    theta = np.arange(N) * BETA_STAR
    theta[2] += 0.4
    scn = Scenario(P, TARGET, positions_from_angles(TARGET, 1.0, theta), horizon=40.0)
    rec = simulate(scn, 0).record
    assert rec.converged and rec.t_c < 10.0
    assert rec.final_angle_error <= 0.005 * BETA_STAR
    assert rec.freq_after_hz <= 4.0


# ---------------------------------------------------------------- (d) determinism


def test_runs_and_rule_are_deterministic() -> None:
    b = Batch(P, (7,), 60.0, download_age=0.05)
    r1 = simulate(scenario_for(b, 7), 7, trace=True)
    r2 = simulate(scenario_for(b, 7), 7, trace=True)
    assert r1.record == r2.record
    assert r1.trace is not None and r2.trace is not None
    assert r1.trace.access_log == r2.trace.access_log
    contexts = [
        ctx(1.0 + 0.4 * k, BETA_STAR + 0.3 * 0.8**k, BETA_STAR, 1.3 + 0.4 * k) for k in range(20)
    ]
    x, y = RuleC(P), RuleC(P)
    assert [x.next_access(c) for c in contexts] == [y.next_access(c) for c in contexts]
