"""``circumnav sim paper``: reproduce Section VII (Table of VII-A, Figs. 2-4)."""

import csv
import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from agent.core.params import ControlParams
from world.sim import native
from world.sim.experiment import Batch, circle_trace, paired_tests, run_rules, summarise
from world.sim.metrics import RunRecord
from world.sim.reference import simulate
from world.sim.scenario import Scenario, off_circle_positions

# Section VII-A as printed: means over 100 runs.
PAPER_VII_A = {
    "A": {"t_c": 6.32, "accesses_before": 316.0, "freq_total_hz": 50.0, "freq_after_hz": 203.0},
    "B": {"t_c": 14.98, "accesses_before": 103.0, "freq_total_hz": 7.0, "freq_after_hz": 7.0},
}
PAPER_VII_B_FREQ_HZ = 0.3
ROWS = (
    ("t_c", "convergence time t_c [s]"),
    ("accesses_before", "accesses before t_c"),
    ("freq_total_hz", "total frequency [Hz] (before t_c / t_c)"),
    ("freq_after_hz", "frequency after t_c [Hz]"),
)
VII_A = ControlParams(n=5, d_star=1.0, kappa=1.0, alpha=0.5)
VII_B = ControlParams(n=5, d_star=1.0, kappa=0.2, alpha=0.4, rule="B")


@dataclass(frozen=True, slots=True)
class PaperSettings:
    runs: int = 100
    seed0: int = 0
    horizon: float = 25.0
    figure_seed: int = 0
    planar_seed: int = 1
    planar_horizon: float = 200.0
    planar_r_min: float = 1.5
    planar_r_max: float = 3.0
    base: ControlParams = VII_A
    planar: ControlParams = VII_B


def format_table(summary: dict[str, dict[str, dict[str, float]]]) -> str:
    lines = [
        f"{'metric':42s} {'rule':4s} {'ours (mean ± std)':>19s} {'paper':>8s} {'ours/paper':>10s}"
    ]
    for key, label in ROWS:
        for rule in ("A", "B"):
            s, paper = summary[rule][key], PAPER_VII_A[rule][key]
            ours = f"{s['mean']:8.2f} ± {s['std']:6.2f}"
            lines.append(
                f"{label:42s} {rule:4s} {ours:>19s} {paper:8.2f} {s['mean'] / paper:10.2f}"
            )
    return "\n".join(lines)


def write_runs_csv(path: Path, records: list[RunRecord]) -> None:
    angles = [{"initial_angles": " ".join(f"{a:.17g}" for a in r.initial_angles)} for r in records]
    rows = [r.as_dict() | a for r, a in zip(records, angles, strict=True)]
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def rates_after(
    accesses: list[tuple[float, int]], n: int, t_c: float, horizon: float
) -> tuple[list[float], list[float]]:
    """Each agent's access rate after t_c [Hz]: its accesses counted over [t_c, T], and
    measured from its intervals ((k - 1) over the time from its first to its k-th access)."""
    counted, steady = [], []
    for i in range(1, n + 1):
        ts = [t for t, a in accesses if a == i and t >= t_c]
        counted.append(len(ts) / (horizon - t_c))
        steady.append((len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 1 else math.nan)
    return counted, steady


def run_planar(st: PaperSettings, out: Path | None) -> dict[str, object]:
    """Section VII-B: Rule B, agents starting away from the circle, exact planar motion."""
    p, target, horizon = st.planar, (0.0, 0.0), st.planar_horizon
    rng = np.random.default_rng(st.planar_seed)
    pos = off_circle_positions(
        rng, target, p.n, st.planar_r_min * p.d_star, st.planar_r_max * p.d_star
    )
    res = simulate(Scenario(p, target, pos, horizon=horizon), st.planar_seed, trace=True)
    tr, rec = res.trace, res.record
    assert tr is not None
    on_circle = (
        t
        for t, ps in zip(tr.t, tr.pos, strict=True)
        if all(abs(math.dist(y, target) - p.d_star) <= 0.01 * p.d_star for y in ps)
    )
    after, steady = rates_after(tr.accesses, p.n, rec.t_c, horizon)
    if out is not None:
        from world.sim.figures import plot_planar

        title = f"Section VII-B: N={p.n}, κ={p.kappa}, α={p.alpha}, Rule B"
        plot_planar(tr, p.n, target, out / "fig4_planar_rule_b.png", title)
    return {
        "settings": {k: getattr(p, k) for k in ("n", "kappa", "alpha", "d_star", "rule")}
        | {"seed": st.planar_seed, "horizon": horizon, "initial_positions": [list(y) for y in pos]},
        "distance_error_final": [abs(math.hypot(*y) - p.d_star) for y in res.final_positions],
        "t_distance_1pct": next(on_circle, math.nan),
        "t_c": rec.t_c,
        "beta_final": tr.beta[-1],
        "beta_target": 2 * math.pi / p.n,
        "freq_per_agent_hz": [a.counters.accesses / horizon for a in res.agents],
        "freq_per_agent_after_hz": after if rec.converged else [math.nan] * p.n,
        "freq_per_agent_steady_hz": steady,
        "freq_predicted_hz": p.kappa * (p.alpha + p.beta_star) / p.beta_star,
        "paper_freq_per_agent_hz": PAPER_VII_B_FREQ_HZ,
        "measurements": rec.measurements,
    }


def _draw(conn, st: PaperSettings, out: Path) -> None:  # type: ignore[no-untyped-def]
    """The figure writer: Fig. 4, then Figs. 2-3 from the (trace, title, file name) sent."""
    from world.sim.figures import plot_angles

    run_planar(st, out)
    for trace, title, name in conn.recv():
        plot_angles(trace, st.base.n, title, out / name)


def run_paper(st: PaperSettings, out: Path | None, progress: bool = True) -> dict[str, object]:
    """Section VII.  A child forked first draws the figures (``_draw``; importing matplotlib and
    drawing take longer than the rest).  On a fresh install the kernel compiles in another child
    (``native.prepare``) while this process runs Section VII-B."""
    writer = None
    if out is not None:
        import multiprocessing as mp

        out.mkdir(parents=True, exist_ok=True)
        ctx = mp.get_context("fork")
        conn, child = ctx.Pipe()
        writer = ctx.Process(target=_draw, args=(child, st, out), daemon=True)
        writer.start()
    native.prepare()
    planar = run_planar(st, None)
    seeds = tuple(range(st.seed0, st.seed0 + st.runs))
    batches = {r: Batch(replace(st.base, rule=r), seeds, st.horizon) for r in "AB"}
    if writer is not None:
        figs = (("A", "fig2_beta_rule_a.png", "Fig. 2"), ("B", "fig3_beta_rule_b.png", "Fig. 3"))
        seed = st.figure_seed
        title = "{}: β_i(t), Rule {}, seed " + str(seed)
        conn.send([(circle_trace(batches[r], seed), title.format(fig, r), f) for r, f, fig in figs])
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=2 * len(seeds), desc="VII-A runs", unit="run")
    records, timings = run_rules(batches, bar.update if bar is not None else None)
    if bar is not None:
        bar.close()
    result: dict[str, object] = {
        **{rule: summarise(recs) for rule, recs in records.items()},
        "paired_tests_A_vs_B": paired_tests(records["A"], records["B"]),
        "paper": PAPER_VII_A,
        "planar_VII_B": planar,
        "settings": {
            "runs": st.runs,
            "seed0": st.seed0,
            "horizon": st.horizon,
            "params": asdict(st.base),
            "initial_conditions": "seed s: N i.i.d. uniform angles on the circle, sorted ccw",
            "t0": "snapshot",
            "engine": {r: b.resolved_engine() for r, b in batches.items()},
        },
        "wall_time_s": timings,
    }
    if out is not None:
        (out / "summary.json").write_text(json.dumps(result, indent=2, default=float))
        write_runs_csv(out / "runs.csv", records["A"] + records["B"])
    if writer is not None:
        writer.join()
        if writer.exitcode != 0:
            raise RuntimeError(f"the figure writer failed (exit status {writer.exitcode})")
    return result


def print_report(result: dict[str, Any]) -> None:
    print("\nSection VII-A: N = 5, T = 25 s, κ = 1, α = 0.5, 100 paired initial conditions\n")
    print(format_table({r: result[r] for r in ("A", "B")}))
    print("\npaired tests, Rule A vs Rule B (t-test p, Wilcoxon p):")
    for name, t in result["paired_tests_A_vs_B"].items():
        print(
            f"  {name:16s} mean diff {t['mean_diff']:9.2f}   p_t = {t['p_t']:.2e}"
            f"   p_w = {t['p_wilcoxon']:.2e}"
        )
    pl = result["planar_VII_B"]
    fa, fs, fc = (pl[f"freq_per_agent_{k}hz"] for k in ("", "steady_", "after_"))
    print(
        "\nSection VII-B: N = 5, κ = 0.2, α = 0.4, Rule B, agents start off the circle\n"
        f"  max final |‖y_i − x‖ − D*| = {max(pl['distance_error_final']):.2e} m;"
        f" within 1% of D* from t = {pl['t_distance_1pct']:.1f} s\n"
        f"  angles converged (1%) at t_c = {pl['t_c']:.1f} s; final β = "
        + ", ".join(f"{b:.4f}" for b in pl["beta_final"])
        + f" (2π/5 = {2 * math.pi / 5:.4f})\n"
        f"  per-agent access frequency: {min(fa):.3f}..{max(fa):.3f} Hz over [0, T]; "
        f"steady state κ(α+β*)/β* = {pl['freq_predicted_hz']:.3f} Hz (paper: about 0.3 Hz)\n"
        f"  after t_c, measured from the intervals: {min(fs):.4f}..{max(fs):.4f} Hz per agent "
        f"(accesses counted over [t_c, T]: {min(fc):.3f}..{max(fc):.3f} Hz)"
    )
