"""Checks every scenario shares: formation, data, processes, and the row builder."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence

from agent.core.geometry import TWO_PI
from deploy.faults.analysis import (
    acked_uploads,
    estimate_offset,
    recovery_time,
    row_problems,
    window_errors,
)
from deploy.faults.results import Check, FaultResult, outcome_of
from deploy.faults.runner import RunRecord
from deploy.faults.settings import TAIL_S, TOL
from world.sim.metrics import winding_number


def acked_by_agent(rec: RunRecord) -> dict[int, list[tuple[float, float]]]:
    """Each agent's acknowledged uploads ``(tau, acked_by)`` from its events (agent clock)."""
    timeout = rec.cfg.cloud.request_timeout_s
    return {
        i: acked_uploads(
            rec.observer.accesses.get(i, []),
            rec.events(i, "timeout", "cloud upload"),
            rec.ends.get(i, []),
            timeout,
            rejects=rec.events(i, "write_rejected"),
        )
        for i in range(1, rec.n + 1)
    }


def data_check(rec: RunRecord) -> tuple[Check, int]:
    """No acknowledged row lost (:func:`row_problems`); the check and the number of agents whose
    acknowledged data is not in the cloud."""
    acked = acked_by_agent(rec)
    problems = row_problems(
        rec.rows, {i: [a for a, _ in v] for i, v in acked.items()}, rec.probe.accesses
    )
    n_acked = sum(len(v) for v in acked.values())
    lost = len({i for i, _ in problems})
    detail = (
        f"{n_acked} of {rec.accesses()} uploads provably acknowledged; final SQLite "
        f"rows {len(rec.rows)}/{rec.n}"
    )
    if problems:
        detail += "; " + "; ".join(why for _, why in problems)
    return Check("data", lost == 0 and n_acked > 0 and len(rec.rows) == rec.n, detail), lost


def process_check(rec: RunRecord) -> Check:
    """Every process of a process run exited 0 and none was left running."""
    if rec.extras.get("virtual"):
        return Check("processes", True, "flown on the virtual clock: no processes")
    import psutil

    def running(pid: int) -> bool:
        try:
            return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
        except psutil.Error:
            return False

    bad = {k: c for k, c in rec.codes.items() if c != 0}
    alive = [k for k, pid in rec.pids.items() if running(pid)]
    return Check(
        "processes",
        not bad and not alive,
        f"exit codes not 0: {bad or 'none'}; left running: {alive or 'none'}",
    )


def formation_check(rec: RunRecord, tol: float = TOL, name: str = "formation") -> Check:
    """Formation over the last TAIL_S: the 90th percentile of the per-sample worst errors
    within ``tol`` (the worst sample is reported too)."""
    t1 = rec.marks["stop"]
    q90 = window_errors(rec.series(), t1 - TAIL_S, t1, rec.n, 0.9)
    worst = window_errors(rec.series(), t1 - TAIL_S, t1, rec.n)
    if q90 is None or worst is None:
        return Check(name, False, "no poses in the tail window")
    d_star = rec.cfg.fleet.d_star
    ok = q90[0] < tol * d_star and q90[1] < tol * TWO_PI / rec.n
    detail = (
        f"last {TAIL_S:.0f} s, p90 (max): |dist-D*| {q90[0]:.3f} "
        f"({worst[0]:.3f}) m, |beta-2pi/N| {q90[1]:.3f} ({worst[1]:.3f}) rad; "
        f"tolerance {tol:.0%} = {tol * d_star:.3f} m, {tol * TWO_PI / rec.n:.3f} rad"
    )
    if not ok:  # what a failure on a machine we cannot look at needs said
        detail += "; " + formation_diagnosis(rec)
    return Check(name, ok, detail)


def formation_diagnosis(rec: RunRecord) -> str:
    """Why a formation may be off, in one line: the final gaps and winding, each agent's last
    (β̂, ω), |x̂ − x|, clock (telemetry stamps vs arrival; its own sync) and clock steps."""
    series = rec.series()
    gaps = " ".join(f"{b:.2f}" for b in series[-1][2]) if series else "-"
    if series:  # Σβ_i = 2πm: m = 2 is the star polygon a ring that wound up forms
        gaps += f" (winding {winding_number(series[-1][2])})"
    t1 = rec.marks.get("stop", math.inf)
    last, clocks, x_err = [], [], []
    tx, ty = rec.target
    for i in range(1, rec.n + 1):
        acc = [a for a in rec.probe.accesses.get(i, []) if a.beta_hat is not None]
        last.append(f"{i}: {acc[-1].beta_hat:.2f}/{acc[-1].omega:.2f}" if acc else f"{i}: -")
        mine = [(m, arr) for m, arr in rec.probe.telemetry if m.agent == i]
        tail = [(m.t, arr) for m, arr in mine if t1 - TAIL_S <= arr <= t1]
        stamp = estimate_offset(tail) - rec.offsets.get(i, 0.0)
        sync = rec.agent_metrics(i).get("clock", {}).get("offset_s", math.nan)
        clocks.append(f"{i}: {1e3 * stamp:+.1f}/{1e3 * sync:+.2f}")
        x = mine[-1][0] if mine else None
        x_err.append("-" if x is None else f"{math.hypot(x.x_hat - tx, x.y_hat - ty):.3f}")
    steps = []
    for name, m in sorted(rec.processes.items()):
        clock = m.get("clock") or {}
        if name == "world":
            main = m.get("main", {})
            clock = {"steps": main.get("clock.steps"), "step_max_ms": main.get("clock.step_max_ms")}
        if clock.get("steps"):
            steps.append(f"{name} {clock['steps']}x up to {clock.get('step_max_ms')} ms")
    return (
        f"gaps at the end [rad] {gaps}; last beta_hat/omega {', '.join(last)}; "
        f"|x_hat - target| [m] {' '.join(x_err)}; "
        f"clocks [ms] (telemetry stamp - arrival over the tail / own sync) "
        f"{', '.join(clocks)}; wall-clock steps followed: {', '.join(steps) or 'none'}"
    )


def finish(
    fault: str,
    parameters: str,
    rec: RunRecord,
    base: RunRecord | None,
    checks: list[Check],
    notes: list[str],
    recovery_s: float = math.nan,
    tol: float = TOL,
    wall_s: float | None = None,
    mission: Check | None = None,
    also: Sequence[RunRecord] = (),
) -> FaultResult:
    """The row of a fleet scenario: the mission check (default: the formation at ``tol``), its
    ``checks``, data and processes; ``also``: its other fleet runs (their stalls count too)."""
    if base is not None and run_kind(base) != run_kind(rec):
        raise ValueError(
            f"{fault}: a {run_kind(rec)} run compared with a {run_kind(base)} "
            "baseline: the extra accesses would compare two ways of flying"
        )
    data, lost = data_check(rec)
    all_checks = [mission or formation_check(rec, tol), *checks, data, process_check(rec)]
    # over the baseline's mission only: a scenario given longer to recover is not charged for it
    extra = rec.accesses(base.marks["stop"]) - base.accesses() if base is not None else None
    stalls = tuple(f"{r.name}: {r.extras['stall']}" for r in (rec, *also) if r.extras.get("stall"))
    notes = [*notes, *(f"starved run {why}" for why in stalls)]
    # the baseline's earlier attempts (rerun.py); a storm made on purpose (``--pauses``)
    notes += [x for x in (rec.extras.get("reran"), rec.extras.get("paused")) if x]
    wall = rec.wall_s if wall_s is None else wall_s
    outcome, text = outcome_of(all_checks), "; ".join(notes)
    row = (fault, parameters, outcome, recovery_s, extra, lost, text, tuple(all_checks), wall)
    return FaultResult(*row, str(rec.run_dir), stalls, run_kind(rec))


def run_kind(rec: RunRecord) -> str:
    """How ``rec`` was flown: ``"virtual"`` or ``"processes"``."""
    return "virtual" if rec.extras.get("virtual") else "processes"


def link_totals(rec: RunRecord, link: str) -> dict[str, float]:
    """Sum of every agent's counters of its own ``link`` model (both legs)."""
    tot: Counter[str] = Counter()
    for i in range(1, rec.n + 1):
        for leg in rec.agent_metrics(i).get(f"link_{link}", {}).values():
            tot.update(leg)
    return dict(tot)


def timeouts(rec: RunRecord) -> int:
    return sum(rec.observer.timeouts.values())


def converge_time(rec: RunRecord, tol: float = TOL) -> float:
    """First time from which the formation stays within ``tol`` (NaN: never)."""
    return recovery_time(rec.series(), 0.0, 0.0, rec.n, rec.cfg.fleet.d_star, tol)
