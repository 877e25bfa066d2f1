"""``circumnav sim readings``: what the two readings of eq. (22) do to Rule A's intervals.

Prints, per time window, the fleet's access rate and the shortest interval between two accesses
of one agent, so Lemma 2's lower bound can be checked: with the "bound" reading the intervals
settle to a positive floor; with the literal reading they shrink like the threshold
ς(t) = ς_0 e^{-λ_ς t} and only the minimum dwell keeps the run finite.
"""

from __future__ import annotations

import json
from dataclasses import replace
from itertools import pairwise
from pathlib import Path

import numpy as np

from agent.core.params import ControlParams, RuleAParams
from world.sim.experiment import Batch, fast_args, initial_angles, scenario_for
from world.sim.fast import RULE_A, run_circle
from world.sim.reference import simulate

BASE = ControlParams(n=5, kappa=1.0, alpha=0.5, rule="A")


def windows_of(log: np.ndarray, edges: list[float]) -> list[dict[str, float]]:
    """log rows (t, agent, beta_hat, tau_next) -> per-window rate and min interval."""
    out = []
    for lo, hi in pairwise(edges):
        sel = (log[:, 0] >= lo) & (log[:, 0] < hi)
        iv = log[sel, 3] - log[sel, 0]
        out.append(
            {
                "from_s": lo,
                "to_s": hi,
                "rate_hz": float(sel.sum() / (hi - lo)),
                "min_interval_s": float(iv.min()) if iv.size else float("nan"),
            }
        )
    return out


def study(
    seed: int = 0,
    bound_horizon: float = 100.0,
    literal_horizon: float = 12.0,
    min_dwell: float = 1e-4,
) -> dict[str, object]:
    p = replace(BASE, min_dwell=min_dwell)
    ka, gamma = fast_args(p)
    th = initial_angles(seed, 5)
    om0 = np.full(5, p.kappa * p.alpha)
    st, log = run_circle(
        th, om0, 1.0, 0.5, RULE_A, bound_horizon, min_dwell, False, ka, gamma, 2_000_000
    )
    log = log[~np.isnan(log[:, 0])]
    bound = {
        "t_c": float(st[0]),
        "dwell_binds": int(st[4]),
        "windows": windows_of(log, [0, 5, 10, 25, 50, 75, bound_horizon]),
    }
    pl = replace(p, rule_a=RuleAParams(reading="literal"))
    b = Batch(pl, (seed,), literal_horizon, engine="reference")
    res = simulate(scenario_for(b, seed), seed, trace=True)
    assert res.trace is not None
    llog = np.array([(t, i, bh, tn) for t, i, bh, _, tn in res.trace.access_log])
    literal = {
        "t_c": res.record.t_c,
        "dwell_binds": res.record.dwell_binds,
        "windows": windows_of(llog, [0, 5, 8, 10, 11, literal_horizon]),
    }
    return {"seed": seed, "min_dwell_s": min_dwell, "bound": bound, "literal": literal}


def print_study(res: dict[str, object]) -> None:
    for name in ("bound", "literal"):
        r = res[name]
        print(
            f"reading '{name}': t_c = {r['t_c']:.2f} s, min-dwell ({res['min_dwell_s']} s) "  # type: ignore[index]
            f"binds {r['dwell_binds']}"
        )  # type: ignore[index]
        for w in r["windows"]:  # type: ignore[index]
            print(
                f"  [{w['from_s']:5.1f}, {w['to_s']:5.1f}) s: {w['rate_hz']:9.1f} Hz (fleet), "
                f"shortest interval {w['min_interval_s']:.3e} s"
            )


def main(out: Path | None, seed: int) -> None:
    res = study(seed)
    print_study(res)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(res, indent=2))
        print(f"wrote {out}")
