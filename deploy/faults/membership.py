"""The membership scenario ``agent_leave`` (docs/FAULTS.md): agent 3 dies for good and the four
left re-form a square, judged against the live ring (:mod:`deploy.launch.observer`)."""

from __future__ import annotations

import math
from pathlib import Path

from deploy.faults.analysis import fmt
from deploy.faults.checks import finish
from deploy.faults.rerun import made_again_if_starved
from deploy.faults.results import Check, FaultResult
from deploy.faults.runner import Action, RunRecord, fault_config, kill, run_fleet
from deploy.faults.settings import FAULT_T, RECOVERY_MISSION_S, TAIL_S

VICTIM = 3
SPACING_TOL = 0.02  # the square's final spacing error, fraction of π/2
RATE_WINDOW_S = 3.0  # the fleet's access rate before the kill: over [FAULT_T - this, FAULT_T]
# The access rate per live agent after re-forming against before the kill: Rule B predicts
# κ(α + 2π/N)/(2π/N), a ratio of 0.94 (N = 4 against 5, κ = 1, α = 0.5); the band is two
# fault-free runs' spread (PHASE_LOCK, cloud_agents.py).  A ring that kept the dead agent's
# row would hold its follower at ω = 0 and poll at 5 Hz.
RATE_BAND = 1.35
LANDED_Z_M = 0.15  # the dead agent's vehicle counts as landed below this height [m]


def rate_per_agent(rec: RunRecord, agents: tuple[int, ...], t0: float, t1: float) -> float:
    """Cloud accesses per second per agent of ``agents`` over [t0, t1) [Hz]."""
    rates = rec.observer.access_rates(t0, t1)
    return sum(rates[i] for i in agents) / max(len(agents), 1)


def _ring_check(rec: RunRecord, kill_t: float) -> tuple[Check, float]:
    """The cloud took the victim off within grace + 2 s of the kill; (check, when)."""
    grace = rec.cfg.membership.grace_s
    left = [
        (t, h["members"])
        for h in rec.observer.ring_history()
        if (t := h["t"]) is not None and t >= kill_t and VICTIM not in h["members"]
    ]
    when = left[0][0] if left else math.nan
    ok = bool(left) and when - kill_t <= grace + 2.0 and left[0][1] == [1, 2, 4, 5]
    history = [(h["version"], h["members"], fmt(h["t"])) for h in rec.observer.ring_history()]
    detail = f"off the ring {fmt(when - kill_t)} s after the kill (grace {grace} s); {history}"
    return Check("ring_without_victim", ok, detail), when


def _landed_check(rec: RunRecord) -> Check:
    """The dead agent's vehicle is on the ground by the end (its radio landed it)."""
    track = rec.probe.poses.get(VICTIM, [])
    z = track[-1][3] if track else math.nan
    return Check("victim_landed", z < LANDED_Z_M, f"vehicle {VICTIM} at z = {fmt(z)} m at the end")


@made_again_if_starved
def agent_leave(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """SIGKILL agent 3 at FAULT_T, no restart: the other four re-form a regular square."""
    cfg = fault_config(seed, {"supervision.restart": "false"})
    acts = [Action(FAULT_T, "kill", kill(f"agent-{VICTIM}"))]
    rec = run_fleet("agent_leave", cfg, out, mission_s=RECOVERY_MISSION_S, actions=acts, poses=True)
    kill_t, stop_t = rec.marks["kill"], rec.marks["stop"]
    victim_code = rec.codes.pop(f"agent-{VICTIM}", None)  # killed on purpose: not a failure
    rec.pids.pop(f"agent-{VICTIM}", None)
    ring_check, left_t = _ring_check(rec, kill_t)
    beta = rec.series()[-1][2] if rec.series() else []  # the live ring's angles at the end
    errors = [abs(b - 2 * math.pi / len(beta)) for b in beta]
    worst = max(errors, default=math.nan)
    slot = math.pi / 2
    square = Check(
        "square",
        len(errors) == 4 and worst <= SPACING_TOL * slot,
        f"final |beta - pi/2| max {fmt(worst, '.4f')} rad over {len(errors)} angles; "
        f"tolerance {SPACING_TOL:.0%} of pi/2 = {SPACING_TOL * slot:.4f} rad",
    )
    before = rate_per_agent(rec, (1, 2, 3, 4, 5), kill_t - RATE_WINDOW_S, kill_t)
    after = rate_per_agent(rec, (1, 2, 4, 5), stop_t - TAIL_S, stop_t)
    ratio = after / before if before > 0 else math.nan
    rate = Check(
        "access_rate",
        1 / RATE_BAND <= ratio <= RATE_BAND,
        f"per live agent {after:.2f} Hz over the last {TAIL_S:.0f} s against {before:.2f} Hz "
        f"before the kill (ratio {fmt(ratio)}; allowed 1/{RATE_BAND} .. {RATE_BAND}); fleet "
        f"{4 * after:.2f} Hz against {5 * before:.2f} Hz",
    )
    stayed = Check(
        "victim_stayed_dead",
        victim_code is not None and victim_code != 0,
        f"agent-{VICTIM} exit code {victim_code} (supervision.restart = false)",
    )
    checks = [ring_check, rate, _landed_check(rec), stayed]
    notes = [
        f"off the ring {fmt(left_t - kill_t)} s after the kill",
        f"access rate per live agent {before:.2f} -> {after:.2f} Hz",
    ]
    params = f"SIGKILL agent {VICTIM} at t={FAULT_T:.0f} s, no restart"
    return finish("agent_leave", params, rec, base, checks, notes, mission=square)
