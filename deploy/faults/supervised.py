"""A process killed from outside and started again by the launcher's supervision
(:mod:`deploy.launch.watch`): the flight and checks ``cloud_kill`` and ``agent_restart``
(deploy/faults/cloud_agents.py) share, and ``supervised_world``: SIGKILL of the world in
flight, its vehicles resumed where its last snapshot left them."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from deploy.faults.analysis import fmt, recovery_time
from deploy.faults.checks import finish
from deploy.faults.rerun import made_again_if_starved
from deploy.faults.results import Check, FaultResult
from deploy.faults.runner import Action, RunRecord, fault_config, kill, run_fleet
from deploy.faults.settings import FAULT_T, MISSION_S, TOL


def _restarts(rec: RunRecord, role: str) -> list[dict[str, Any]]:
    return [r for r in rec.extras["supervision"]["restarts"] if r["role"] == role]


def ready_again_t(rec: RunRecord, role: str) -> float:
    """Mission time [s] at which the supervisor found ``role`` ready after its first restart
    (NaN: never restarted)."""
    restarts = _restarts(rec, role)
    return float(restarts[0]["t"]) if restarts else math.nan


def supervision_checks(rec: RunRecord, role: str) -> list[Check]:
    """The one death of ``role`` (SIGKILL) and its one restart, and no role given up."""
    sup, restarts = rec.extras["supervision"], _restarts(rec, role)
    seen = [(d["role"], d["code"]) for d in sup["deaths"]]
    return [
        Check("death_seen", seen == [(role, -9)], f"deaths recorded: {seen or 'none'}"),
        Check(
            "restarted",
            len(restarts) == 1 and sup["failed"] is None,
            f"restarts of {role}: "
            + (", ".join(f"ready at t = {r['t']:.2f} s ({r['ready_s']:.2f} s)" for r in restarts))
            + f"; given up: {sup['failed'] or 'none'}",
        ),
    ]


JUMP_M = 0.25
"""The farthest a vehicle may be found from its last pose once a restarted world sends again
[m]: its snapshot is at most 1 / SNAPSHOT_HZ old; its start is metres away."""


def no_jump_check(rec: RunRecord, kill_t: float) -> Check:
    """Every vehicle's first pose from the restarted world is near its last one before."""
    jumps = {}
    for i, track in sorted(rec.observer.poses.items()):
        before = [p for p in track if p[0] <= kill_t]
        after = [p for p in track if p[0] > kill_t]
        if before and after:
            (_, x0, y0), (_, x1, y1) = before[-1], after[0]
            jumps[i] = math.hypot(x1 - x0, y1 - y0)
    worst = max(jumps.values(), default=math.inf)
    return Check(
        "no_jump",
        len(jumps) == rec.n and worst < JUMP_M,
        "distance [m] between each vehicle's last pose before the kill and its first after: "
        + ", ".join(f"{i}: {d:.3f}" for i, d in jumps.items())
        + f" (< {JUMP_M})",
    )


def fly_killed(
    name: str, seed: int, out: Path, role: str, *also: Action, mission_s: float = MISSION_S
) -> tuple[RunRecord, float, float, float]:
    """Fly ``name`` with SIGKILL of ``role`` from outside at FAULT_T and the actions ``also``;
    the record, the kill's time and when the supervisor found ``role`` ready again [s], and the
    formation's recovery time from then [s]."""
    acts = [Action(FAULT_T, "kill", kill(role, supervised=True)), *also]
    cfg = fault_config(seed)
    rec = run_fleet(name, cfg, out, mission_s=mission_s, actions=acts, deaths_expected=True)
    kill_t, back_t = rec.marks["kill"], ready_again_t(rec, role)
    rec_s = recovery_time(rec.series(), kill_t, back_t, rec.n, cfg.fleet.d_star, TOL)
    return rec, kill_t, back_t, rec_s


def restart_checks(rec: RunRecord, role: str, rec_s: float, since: str) -> list[Check]:
    """:func:`supervision_checks` and the formation recovered ``since`` the restart."""
    recovered = Check("recovered", math.isfinite(rec_s), f"recovery {fmt(rec_s)} s after {since}")
    return [*supervision_checks(rec, role), recovered]


@made_again_if_starved
def supervised_world(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """SIGKILL the world at FAULT_T; only the supervisor starts it again, its vehicles where
    the last snapshot left them."""
    name, role = "supervised_world", "world"
    rec, kill_t, back_t, rec_s = fly_killed(name, seed, out, role)
    checks = [no_jump_check(rec, kill_t), *restart_checks(rec, role, rec_s, "it was ready")]
    notes = [
        f"{role} ready again {fmt(back_t - kill_t)} s after the kill "
        f"(back-off {rec.cfg.supervision.backoff_s:.1f} s)",
        f"{rec.accesses()} accesses",
    ]
    params = f"SIGKILL {role} at t={FAULT_T:.0f} s from outside; the launcher restarts it"
    return finish(name, params, rec, base, checks, notes, rec_s)
