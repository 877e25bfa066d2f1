"""``circumnav sim readings``: what the two readings of eq. (22) do to Rule A's intervals.

Per time window, the fleet's access rate and the shortest interval (Lemma 2): "bound" settles to
a floor; literal shrinks like ς_0 e^{-λ_ς t} and only the minimum dwell keeps the run finite.
"""

import json
import math
from dataclasses import replace
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

from agent.core.params import ControlParams, RuleAParams
from world.sim.experiment import Batch, circle_log, scenario_for
from world.sim.reference import simulate

BASE = ControlParams(n=5, kappa=1.0, alpha=0.5, rule="A")


def windows_of(log: np.ndarray, edges: list[float]) -> list[dict[str, float]]:
    """log rows (t, agent, beta_hat, tau_next) -> per-window rate and min interval."""
    out = []
    for lo, hi in pairwise(edges):
        sel = (log[:, 0] >= lo) & (log[:, 0] < hi)
        iv = log[sel, 3] - log[sel, 0]
        rate, shortest = float(sel.sum() / (hi - lo)), float(iv.min()) if iv.size else math.nan
        out.append({"from_s": lo, "to_s": hi, "rate_hz": rate, "min_interval_s": shortest})
    return out


def study(seed: int = 0) -> dict[str, Any]:
    """Seed ``seed`` read "bound" over 100 s and literally over 12 s, the dwell at 0.1 ms."""
    p = replace(BASE, min_dwell=1e-4)
    st, log = circle_log(Batch(p, (seed,), 100.0), seed, 2_000_000)
    edges = [0, 5, 10, 25, 50, 75, 100.0]
    bound = {"t_c": float(st[0]), "dwell_binds": int(st[4]), "windows": windows_of(log, edges)}
    pl = replace(p, rule_a=RuleAParams(reading="literal"))
    b = Batch(pl, (seed,), 12.0, engine="reference")
    res = simulate(scenario_for(b, seed), seed, trace=True)
    assert res.trace is not None
    llog = np.array([(t, i, bh, tn) for t, i, bh, _, tn in res.trace.access_log])
    r, edges = res.record, [0, 5, 8, 10, 11, 12.0]
    literal = {"t_c": r.t_c, "dwell_binds": r.dwell_binds, "windows": windows_of(llog, edges)}
    return {"seed": seed, "min_dwell_s": p.min_dwell, "bound": bound, "literal": literal}


def print_study(res: dict[str, Any]) -> None:
    for name in ("bound", "literal"):
        r = res[name]
        print(
            f"reading '{name}': t_c = {r['t_c']:.2f} s, min-dwell ({res['min_dwell_s']} s) "
            f"binds {r['dwell_binds']}"
        )
        for w in r["windows"]:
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
