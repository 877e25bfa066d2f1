"""``circumnav sim compare``: Rules A, B and C on the same seeded initial conditions, with
paired tests and a Pareto plot (t_c against accesses, one point per run).

Section VII-A's setting unless changed (``params_for``).  ``--suite`` is the robustness table
of docs/RULES.md: the base, 50 ms-old downloads, N = 10 and N = 20; each row says how often the
minimum dwell bound an interval (at N = 20 Rule A asks for intervals below 1 ms).
"""

import itertools
import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from world.sim.experiment import Batch, paired_tests, params_for, run_rules, summarise
from world.sim.figures import plot_pareto
from world.sim.metrics import RunRecord

RULES = ("A", "B", "C")


@dataclass(frozen=True, slots=True)
class Setting:
    label: str
    n: int = 5
    horizon: float = 25.0
    download_age: float = 0.0
    runs: int = 100
    lookahead: float = 1.0  # Rule C's ℓ, (C0)


SUITE = (
    Setting("base (VII-A)"),
    Setting("downloads 50 ms old", download_age=0.05),
    Setting("N = 10", n=10, horizon=100.0),
    Setting("N = 20", n=20, horizon=250.0),
)


def run_setting(st: Setting, progress: Any = None) -> dict[str, Any]:
    seeds = tuple(range(st.runs))
    batches = {
        r: Batch(params_for(r, st.n, st.lookahead), seeds, st.horizon, download_age=st.download_age)
        for r in RULES
    }
    recs, wall = run_rules(batches, progress)
    return {
        "setting": asdict(st),
        "wall_s": wall,
        "records": recs,
        "summary": {r: summarise(v) for r, v in recs.items()},
        "dwell": {r: dwell_binds(v) for r, v in recs.items()},
        "tests": {
            f"{a}_vs_{b}": paired_tests(recs[a], recs[b])
            for a, b in itertools.combinations(RULES, 2)
        },
    }


def dwell_binds(recs: list[RunRecord]) -> dict[str, float]:
    """How often the minimum dwell changed an interval: in total, per access, in how many runs."""
    binds = sum(r.dwell_binds for r in recs)
    accesses = sum(r.accesses_total for r in recs)
    return {
        "binds": binds,
        "share": binds / accesses if accesses else 0.0,
        "runs": sum(1 for r in recs if r.dwell_binds > 0),
    }


def format_setting(res: dict[str, Any]) -> str:
    st = res["setting"]
    lines = [
        f"{st['label']}: N = {st['n']}, T = {st['horizon']} s, download age "
        f"{st['download_age'] * 1e3:.0f} ms, {st['runs']} paired runs, Rule C lookahead "
        f"{st['lookahead']:g}",
        f"  {'rule':4s} {'converged':>9s} {'t_c mean ± std (worst)':>26s} "
        f"{'accesses before (worst)':>24s} {'rate after [Hz] (worst)':>24s} "
        f"{'min-dwell binds':>22s}",
    ]
    for rule, s in res["summary"].items():
        tc, ab, fa = s["t_c"], s["accesses_before"], s["freq_after_hz"]
        d = res["dwell"][rule]
        lines.append(
            f"  {rule:4s} {s['runs']['converged']:4d}/{s['runs']['n']:<4d} "
            f"{tc['mean']:8.2f} ± {tc['std']:5.2f} ({tc['worst']:6.2f}) "
            f"{ab['mean']:10.1f} ({ab['worst']:6.0f})      "
            f"{fa['mean']:9.2f} ({fa['worst']:7.2f}) "
            f"{d['share']:8.2%} of accesses, {d['runs']:3d} runs"
        )
    for name, t in res["tests"].items():
        parts = [f"{m}: Δ={v['mean_diff']:+.2f} p={v['p_t']:.1e}" for m, v in t.items()]
        lines.append(f"  paired {name}: " + "; ".join(parts))
    return "\n".join(lines)


def main(out: Path, suite: bool, st: Setting, progress: bool = True) -> None:
    from tqdm import tqdm

    settings = tuple(replace(s, lookahead=st.lookahead) for s in SUITE) if suite else (st,)
    total = sum(s.runs for s in settings) * len(RULES)
    bar = tqdm(total=total, desc="runs", unit="run", disable=not progress)
    results = []
    out.mkdir(parents=True, exist_ok=True)
    for k, s in enumerate(settings):
        res = run_setting(s, progress=bar.update)
        results.append(res)
        plot_pareto(
            res["records"], out / f"pareto_{k}.png", f"{s.label}: t_c vs accesses before t_c"
        )
    bar.close()
    for res in results:
        print(format_setting(res) + "\n")
    blob = [{k: v for k, v in r.items() if k != "records"} for r in results]
    (out / "compare.json").write_text(json.dumps(blob, indent=2, default=float))
    rows = [
        {"setting": r["setting"]["label"], **rec.as_dict()}
        for r in results
        for recs in r["records"].values()
        for rec in recs
    ]
    (out / "runs.jsonl").write_text("".join(json.dumps(row, default=float) + "\n" for row in rows))
    print(f"wrote {out}/compare.json, runs.jsonl, pareto_*.png")
