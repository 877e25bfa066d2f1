"""Batches of seeded runs, with a fast engine where it applies and the reference elsewhere.

A batch is a function of (parameters, seeds, horizon, options): the initial angles of seed s are
``on_circle_angles(default_rng(s), N, sort)``, identical for every rule, so runs pair up.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from agent.core.params import ControlParams
from agent.core.rule_a import RuleAConstants
from world.sim.metrics import RunRecord
from world.sim.reference import Trace, simulate
from world.sim.scenario import (
    FirstAccesses,
    Scenario,
    T0Omega,
    T0Policy,
    on_circle_angles,
    positions_from_angles,
)

Engine = Literal["auto", "fast", "reference"]
TARGET = (0.0, 0.0)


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
    return Scenario(
        batch.params,
        TARGET,
        positions_from_angles(TARGET, batch.params.d_star, theta),
        horizon=batch.horizon,
        download_age=batch.download_age,
        t0=batch.t0,
        first_accesses=batch.first_accesses,
        t0_omega=batch.t0_omega,
    )


def snapshot_omegas(batch: Batch, thetas: np.ndarray) -> np.ndarray:
    """ω of the t = 0 snapshot rows, one row of N per run (``batch.t0_omega``)."""
    p = batch.params
    if batch.t0_omega == "alpha":
        return np.full(thetas.shape, p.kappa * p.alpha)
    beta0 = np.mod(np.roll(thetas, -1, axis=1) - thetas, 2.0 * math.pi)
    return p.kappa * (p.alpha + beta0)


def fast_args(p: ControlParams) -> tuple[np.ndarray, np.ndarray]:
    """Rule A's constants packed for the numba kernel (also valid, unused, for Rule B)."""
    k = RuleAConstants.from_params(replace(p, rule="A"))
    ka = np.array([k.kappa, k.a, k.b, k.sigma0, k.eta0, k.delta, k.c])
    return ka, np.array(k.gamma)


def _record_from_stats(batch: Batch, seed: int, theta: np.ndarray, st: np.ndarray) -> RunRecord:
    t_c = float(st[0])
    m = int(st[8])
    return RunRecord(
        seed=seed,
        rule=batch.params.rule,
        n=batch.params.n,
        horizon=batch.horizon,
        initial_angles=tuple(float(a) for a in theta),
        winding=m,
        degenerate=math.gcd(m, batch.params.n) > 1,
        converged=not math.isnan(t_c),
        t_c=t_c,
        accesses_before=int(st[1]),
        accesses_after=int(st[2]),
        measurements=int(st[3]),
        dwell_binds=int(st[4]),
        min_interval=float(st[5]),
        events=int(st[6]),
        final_angle_error=float(st[7]),
        winding_initial=int(st[9]),
        waves=int(st[10]),
    )


def run_batch(
    batch: Batch, progress: Callable[[int], None] | None = None, chunk: int = 25
) -> list[RunRecord]:
    """All runs of ``batch``; ``progress(k)`` is called after each k runs complete."""
    engine = batch.resolved_engine()
    p = batch.params
    records: list[RunRecord] = []
    if engine == "reference":
        for s in batch.seeds:
            records.append(simulate(scenario_for(batch, s), s).record)
            if progress:
                progress(1)
        return records
    from world.sim.fast import RULE_A, RULE_B, run_many

    ka, gamma = fast_args(p)
    rule = RULE_A if p.rule == "A" else RULE_B
    seeds = list(batch.seeds)
    for start in range(0, len(seeds), chunk):
        part = seeds[start : start + chunk]
        thetas = np.array([initial_angles(s, p.n, batch.sort) for s in part])
        om0s = snapshot_omegas(batch, thetas)
        at_once = batch.first_accesses == "at_once"
        stats = run_many(
            thetas, om0s, p.kappa, p.alpha, rule, batch.horizon, p.min_dwell, at_once, ka, gamma
        )
        for s, th, st in zip(part, thetas, stats, strict=True):
            records.append(_record_from_stats(batch, s, th, st))
        if progress:
            progress(len(part))
    return records


def circle_trace(batch: Batch, seed: int, log_cap: int = 1_000_000) -> Trace:
    """β_i(t) at every access of run ``seed`` (the fast engine's log, for figures): on the
    circle θ_i(t) is piecewise linear, its speed set to κ(α + β̂) at each access."""
    from world.sim.fast import RULE_A, RULE_B, run_circle

    p = batch.params
    ka, gamma = fast_args(p)
    th0 = initial_angles(seed, p.n, batch.sort)
    om0 = snapshot_omegas(batch, th0[None, :])[0]
    rule = RULE_A if p.rule == "A" else RULE_B
    _, log = run_circle(
        th0,
        om0,
        p.kappa,
        p.alpha,
        rule,
        batch.horizon,
        p.min_dwell,
        batch.first_accesses == "at_once",
        ka,
        gamma,
        log_cap,
    )
    log = log[~np.isnan(log[:, 0])]
    th, ti, om = th0.copy(), np.zeros(p.n), np.full(p.n, p.kappa * p.alpha)
    tr = Trace()
    for t, agent, beta_hat, _ in log:
        k = int(agent) - 1
        th[k] += om[k] * (t - ti[k])
        ti[k], om[k] = t, p.kappa * (p.alpha + beta_hat)
        now = th + om * (t - ti)
        tr.t.append(float(t))
        tr.beta.append(list(np.mod(np.roll(now, -1) - now, 2.0 * math.pi)))
    return tr


METRICS = ("t_c", "accesses_before", "freq_total_hz", "freq_after_hz", "freq_overall_hz")


def metric(r: RunRecord, name: str) -> float:
    """Per-run metric by summary name.  ``freq_total_hz`` is the paper's "total frequency":
    accesses before t_c over t_c (316/6.32 = 50 Hz, 103/14.98 = 6.9 Hz in the paper);
    ``freq_overall_hz`` counts every access over [0, T]."""
    if name == "t_c":
        return r.t_c
    if name == "accesses_before":
        return float(r.accesses_before)
    if name == "freq_total_hz":
        return r.freq_before_hz
    if name == "freq_after_hz":
        return r.freq_after_hz
    if name == "freq_overall_hz":
        return r.freq_total_hz
    raise KeyError(name)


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
        x = np.array([metric(p, name) for p, _ in pairs])
        y = np.array([metric(q, name) for _, q in pairs])
        ok = np.isfinite(x) & np.isfinite(y)
        x, y = x[ok], y[ok]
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
