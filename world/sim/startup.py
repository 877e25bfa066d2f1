"""``circumnav sim startup``: Rule A's Section VII-A table under each start-up convention.

The paper does not fix them (``Scenario.t0``, ``first_accesses``, ``t0_omega``); they move Rule
A's access counts by a third, through the number of access waves after t_c (about 150 Hz each).
"""

from collections import Counter

import numpy as np

from agent.core.params import ControlParams
from world.sim.experiment import Batch, run_batch
from world.sim.scenario import FirstAccesses, T0Omega, T0Policy

Convention = tuple[T0Policy, FirstAccesses, T0Omega]
BASE = ControlParams(n=5, d_star=1.0, kappa=1.0, alpha=0.5, rule="A")
# (t0, first_accesses, t0_omega); the sequential ones run on the reference simulator
CONVENTIONS: tuple[Convention, ...] = (
    ("snapshot", "in_turn", "alpha"),
    ("snapshot", "in_turn", "alpha_beta"),
    ("snapshot", "at_once", "alpha"),
    ("snapshot", "at_once", "alpha_beta"),
    ("sequential", "in_turn", "alpha"),
    ("sequential", "at_once", "alpha"),
)


def row(c: Convention, runs: int) -> dict[str, object]:
    """Rule A on seeds 0..runs - 1 under convention ``c``: its row of the table."""
    t0, first, omega = c
    batch = Batch(BASE, tuple(range(runs)), 25.0, t0=t0, first_accesses=first, t0_omega=omega)
    recs = run_batch(batch)
    conv = [r for r in recs if r.converged]
    f = np.array([r.freq_after_hz for r in conv])
    waves = Counter(r.waves for r in conv)
    return {
        "convention": f"{t0}, {first}" if t0 == "sequential" else f"{t0}, {first}, ω(0) = {omega}",
        "runs": len(recs),
        "converged": len(conv),
        "t_c": float(np.mean([r.t_c for r in conv])),
        "accesses_before": float(np.mean([r.accesses_before for r in conv])),
        "freq_after_hz": float(f.mean()),
        "waves": {int(k): waves[k] for k in sorted(waves)},
        "runs_400_hz_or_more": int((f >= 400.0).sum()),
    }


def format_rows(rows: list[dict[str, object]]) -> str:
    lines = [
        "| start-up convention | t_c [s] | accesses before t_c | rate after t_c [Hz] "
        "| runs with 1 / 2 / 3 / 4 waves | runs >= 400 Hz |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        w = r["waves"]
        split = " / ".join(str(w.get(k, 0)) for k in (1, 2, 3, 4))  # type: ignore[union-attr]
        lines.append(
            f"| {r['convention']} | {r['t_c']:.2f} | {r['accesses_before']:.0f} | "
            f"{r['freq_after_hz']:.0f} | {split} | {r['runs_400_hz_or_more']} |"
        )
    return "\n".join(lines)


def main(runs: int = 100) -> None:
    rows = [row(c, runs) for c in CONVENTIONS]
    print(f"Rule A, Section VII-A (N = 5, κ = 1, α = 0.5, T = 25 s), seeds 0..{runs - 1}:\n")
    print(format_rows(rows))
