"""Batches of seeded runs, with a fast engine where it applies and the reference elsewhere.

A batch is a function of (parameters, seeds, horizon, options): the initial angles of seed s are
``on_circle_angles(default_rng(s), N, sort)``, identical for every rule, so runs pair up.
"""

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np

from agent.core.graph import ring_constants
from agent.core.params import ControlParams, RuleAParams, RuleCParams
from agent.core.rule_a import RuleAConstants
from deploy.base.starts import on_circle_angles, positions_from_angles
from world.sim.layout import RULE_A, RULE_B
from world.sim.metrics import RunRecord
from world.sim.reference import Trace, simulate
from world.sim.scenario import FirstAccesses, Scenario, T0Omega, T0Policy

Engine = Literal["auto", "fast", "reference"]
TARGET = (0.0, 0.0)


def params_for(rule: str, n: int, lookahead: float = 1.0) -> ControlParams:
    """The VII-A gains (D* = 1, κ = 1, α = 0.5: the defaults) at any N; Rule A's λ_ς is kept
    below κλ(N) (0.98 κλ for N > 5)."""
    rule_c = RuleCParams(lookahead=lookahead)
    p = ControlParams(n=n, d_star=1.0, kappa=1.0, alpha=0.5, rule=rule, rule_c=rule_c)  # type: ignore[arg-type]
    if rule == "A" and n != 5:
        lam = ring_constants(n, p.kappa).lam
        p = replace(p, rule_a=RuleAParams(lambda_sigma=0.98 * p.kappa * lam))
    return p


@dataclass(frozen=True, slots=True)
class Batch:
    """Runs on the circle (Section VII-A) for ``seeds``."""

    params: ControlParams
    seeds: tuple[int, ...]
    horizon: float = 25.0
    sort: bool = True
    download_age: float = 0.0
    engine: Engine = "auto"
    t0: T0Policy = "snapshot"
    first_accesses: FirstAccesses = "in_turn"
    t0_omega: T0Omega = "alpha"

    def fast_applies(self) -> bool:
        p = self.params
        return (
            p.rule in ("A", "B")
            and p.rule_a.reading == "bound"
            and self.download_age == 0.0
            and self.t0 == "snapshot"
            and p.min_dwell > 0.0
            and p.min_separation == 0.0  # the paper's law only: no safety layer on that path
            and not p.fresh_bearing
        )

    def resolved_engine(self) -> Literal["fast", "reference"]:
        if self.engine == "auto":
            return "fast" if self.fast_applies() else "reference"
        if self.engine == "fast" and not self.fast_applies():
            raise ValueError(
                "engine = 'fast': only Rules A ('bound' reading) and B with download_age = 0, "
                "t0 = 'snapshot', min_dwell > 0, no separation guard and no fresh_bearing have "
                "a fast path; use engine = 'reference'"
            )
        return self.engine


def initial_angles(seed: int, n: int, sort: bool = True) -> np.ndarray:
    return on_circle_angles(np.random.default_rng(seed), n, sort)


def scenario_for(batch: Batch, seed: int) -> Scenario:
    theta = initial_angles(seed, batch.params.n, batch.sort)
    shared = ("horizon", "download_age", "t0", "first_accesses", "t0_omega")
    start = positions_from_angles(TARGET, batch.params.d_star, theta)
    return Scenario(batch.params, TARGET, start, **{k: getattr(batch, k) for k in shared})


def fast_args(p: ControlParams) -> tuple[np.ndarray, np.ndarray]:
    """Rule A's constants packed for the numba kernel (also valid, unused, for Rule B)."""
    k = RuleAConstants.from_params(replace(p, rule="A"))
    ka = np.array([k.kappa, k.a, k.b, k.sigma0, k.eta0, k.delta, k.c])
    return ka, np.array(k.gamma)


def kernel_args(batch: Batch, thetas: np.ndarray) -> tuple[Any, ...]:
    """The arguments of ``fast.run_many`` (``thetas[r]``: run r) or, for one run's angles,
    of ``fast.run_circle`` before ``log_cap``; ω of the t = 0 rows per ``batch.t0_omega``."""
    p = batch.params
    if batch.t0_omega == "alpha":
        om0 = np.full(thetas.shape, p.kappa * p.alpha)
    else:
        om0 = p.kappa * (p.alpha + np.mod(np.roll(thetas, -1, axis=-1) - thetas, 2.0 * math.pi))
    rule = RULE_A if p.rule == "A" else RULE_B
    at_once = batch.first_accesses == "at_once"
    return thetas, om0, p.kappa, p.alpha, rule, batch.horizon, p.min_dwell, at_once, *fast_args(p)


def run_batch(
    batch: Batch, progress: Callable[[int], None] | None = None, chunk: int = 25
) -> list[RunRecord]:
    """All runs of ``batch``; ``progress(k)`` is called after each k runs complete."""
    records: list[RunRecord] = []
    if batch.resolved_engine() == "reference":
        for s in batch.seeds:
            records.append(simulate(scenario_for(batch, s), s).record)
            if progress:
                progress(1)
        return records
    from world.sim.fast import run_many

    for start in range(0, len(batch.seeds), chunk):
        part = batch.seeds[start : start + chunk]
        thetas = np.array([initial_angles(s, batch.params.n, batch.sort) for s in part])
        stats = run_many(*kernel_args(batch, thetas))
        for s, th, st in zip(part, thetas, stats, strict=True):
            records.append(RunRecord.from_stats(s, batch.params.rule, batch.horizon, th, st))
        if progress:
            progress(len(part))
    return records


def run_rules(
    batches: dict[str, Batch], progress: Callable[[int], None] | None = None
) -> tuple[dict[str, list[RunRecord]], dict[str, float]]:
    """The records of each rule's batch, and the seconds each took."""
    records: dict[str, list[RunRecord]] = {}
    wall: dict[str, float] = {}
    for rule, batch in batches.items():
        t0 = time.perf_counter()
        records[rule] = run_batch(batch, progress)
        wall[rule] = time.perf_counter() - t0
    return records, wall


def circle_log(batch: Batch, seed: int, log_cap: int = 1_000_000) -> tuple[np.ndarray, np.ndarray]:
    """Run ``seed`` on the fast engine: its stats and its accesses (t, agent, β̂, τ_next)."""
    from world.sim.fast import run_circle

    th0 = initial_angles(seed, batch.params.n, batch.sort)
    st, log = run_circle(*kernel_args(batch, th0), log_cap)
    return st, log[~np.isnan(log[:, 0])]  # the rows past the last access are NaN


def circle_trace(batch: Batch, seed: int, log_cap: int = 1_000_000) -> Trace:
    """β_i(t) at every access of run ``seed`` (for figures): on the circle θ_i(t) is piecewise
    linear, its speed set to κ(α + β̂) at each access.  In Python floats: the arithmetic of
    float64 arrays, without their cost per element."""
    p = batch.params
    n, two_pi = p.n, 2.0 * math.pi
    _, log = circle_log(batch, seed, log_cap)
    th = [float(x) for x in initial_angles(seed, n, batch.sort)]
    ti, om = [0.0] * n, [p.kappa * p.alpha] * n
    tr = Trace()
    for t, agent, beta_hat, _ in log.tolist():
        k = int(agent) - 1
        th[k] += om[k] * (t - ti[k])
        ti[k], om[k] = t, p.kappa * (p.alpha + beta_hat)
        now = [th[i] + om[i] * (t - ti[i]) for i in range(n)]
        tr.t.append(t)
        tr.beta.append([(now[(i + 1) % n] - now[i]) % two_pi for i in range(n)])
    return tr


# summary name -> RunRecord attribute: "freq_total_hz" is the paper's "total frequency",
# accesses before t_c over t_c (316/6.32 = 50 Hz); "freq_overall_hz" counts [0, T]
METRICS = {
    "t_c": "t_c",
    "accesses_before": "accesses_before",
    "freq_total_hz": "freq_before_hz",
    "freq_after_hz": "freq_after_hz",
    "freq_overall_hz": "freq_total_hz",
}


def metric(r: RunRecord, name: str) -> float:
    """Per-run metric by summary name (``METRICS``; KeyError for another)."""
    return float(getattr(r, METRICS[name]))


def summarise(records: Sequence[RunRecord]) -> dict[str, dict[str, float]]:
    """mean, std (ddof = 1), worst and n over the converged runs, for every metric."""
    out: dict[str, dict[str, float]] = {}
    conv = [r for r in records if r.converged]
    for name in METRICS:
        v = np.array([metric(r, name) for r in conv], dtype=float)
        v = v[np.isfinite(v)]
        out[name] = {
            "mean": float(v.mean()) if v.size else math.nan,
            "std": float(v.std(ddof=1)) if v.size > 1 else math.nan,
            "worst": float(v.max()) if v.size else math.nan,
            "n": int(v.size),
        }
    out["runs"] = {"n": len(records), "converged": len(conv)}
    return out


def paired_tests(a: Sequence[RunRecord], b: Sequence[RunRecord]) -> dict[str, dict[str, float]]:
    """Paired t-test and Wilcoxon signed-rank test of A vs B on the runs where both converged."""
    from world.sim.stats import ttest_rel, wilcoxon

    by_seed = {r.seed: r for r in b if r.converged}
    pairs = [(r, by_seed[r.seed]) for r in a if r.converged and r.seed in by_seed]
    out: dict[str, dict[str, float]] = {}
    for name in ("t_c", "accesses_before", "freq_after_hz"):
        xy = np.array([(metric(p, name), metric(q, name)) for p, q in pairs]).reshape(-1, 2)
        x, y = xy[np.isfinite(xy).all(axis=1)].T
        if x.size < 3:
            continue
        t, p_t = ttest_rel(x, y)
        out[name] = {
            "n": int(x.size),
            "mean_diff": float(np.mean(x - y)),
            "t": t,
            "p_t": p_t,
            "p_wilcoxon": wilcoxon(x, y),
        }
    return out
