"""``circumnav sim startup``: Rule A's Section VII-A table under each start-up convention.

The paper does not say what the cloud holds at t = 0 nor how the N first accesses see each
other; the conventions (``Scenario.t0``, ``first_accesses``, ``t0_omega``) move Rule A's access
counts by a third, through the number of waves of accesses that run around the ring after t_c
(each wave adds about 150 Hz).  Every convention runs on the same 100 starts; the snapshot
ones on the fast engine, the sequential ones on the reference simulator (slower).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, replace

import numpy as np

from agent.core.params import ControlParams
from world.sim.experiment import Batch, run_batch
from world.sim.metrics import RunRecord

BASE = ControlParams(n=5, d_star=1.0, kappa=1.0, alpha=0.5, rule="A")


@dataclass(frozen=True, slots=True)
class Convention:
    t0: str
    first_accesses: str
    t0_omega: str

    @property
    def label(self) -> str:
        if self.t0 == "sequential":
            return f"sequential, {self.first_accesses}"
        return f"snapshot, {self.first_accesses}, ω(0) = {self.t0_omega}"


CONVENTIONS = (
    Convention("snapshot", "in_turn", "alpha"),
    Convention("snapshot", "in_turn", "alpha_beta"),
    Convention("snapshot", "at_once", "alpha"),
    Convention("snapshot", "at_once", "alpha_beta"),
    Convention("sequential", "in_turn", "alpha"),
    Convention("sequential", "at_once", "alpha"),
)


def run_convention(c: Convention, runs: int = 100, rule: str = "A") -> list[RunRecord]:
    batch = Batch(
        replace(BASE, rule=rule),  # type: ignore[arg-type]
        tuple(range(runs)),
        25.0,
        t0=c.t0,  # type: ignore[arg-type]
        first_accesses=c.first_accesses,  # type: ignore[arg-type]
        t0_omega=c.t0_omega,  # type: ignore[arg-type]
    )
    return run_batch(batch)


def row(c: Convention, recs: list[RunRecord]) -> dict[str, object]:
    conv = [r for r in recs if r.converged]
    f = np.array([r.freq_after_hz for r in conv])
    waves = Counter(r.waves for r in conv)
    return {
        "convention": c.label,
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


def main(runs: int = 100) -> list[dict[str, object]]:
    rows = [row(c, run_convention(c, runs)) for c in CONVENTIONS]
    print(f"Rule A, Section VII-A (N = 5, κ = 1, α = 0.5, T = 25 s), seeds 0..{runs - 1}:\n")
    print(format_rows(rows))
    return rows
