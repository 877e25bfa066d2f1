"""Constants of the fault suite: the fleet, the mission's timing, tolerances and the seed."""

from __future__ import annotations

N = 5
MISSION_S = 25.0  # mission time of every run [s]
FAULT_T = 8.0  # when a timed fault starts [s]; the baseline is formed within 10 % by ~6 s
RECOVERY_MISSION_S = 30.0  # the partition scenarios: the whole ring piles up behind the cut
# agent (or drifts from its slot) and re-spreads; 5 s more than MISSION_S to judge the tail
TAIL_S = 5.0  # the formation is judged over the last TAIL_S of the mission [s]
TOL = 0.10  # formation tolerance, fraction of D* and of 2π/N
LOOSE = 0.30  # the looser tolerance of a fleet flying through a lossy, late radio link
NOISY = 0.20  # the formation tolerance under 1 cm mocap noise: each agent balances its gaps
# about its own x_hat, which the mocap scenario bounds by TOL * D* = 0.1 m at the end; two
# neighbours' centres 0.2 m apart make up to 0.2 rad (16 % of 2pi/5) of physical gap error
ACK_MARGIN_S = 0.1  # scheduling slack added to the request timeout when reading acks [s]
STALL_LATE_MEAN_MS = 3.0  # a run whose world ticks are later than this on average: starved
STALL_OVERRUN_FRACTION = 0.02
"""A run in which more than this fraction of the world's 200 Hz ticks started a whole tick
late was made on a starved machine (throughout, not stalled once); quiet runs stay under 1 %,
with a mean lateness under STALL_LATE_MEAN_MS even when starved."""
STALL_STEAL_PCT = 10.0
"""A run during which the hypervisor took at least this share of the CPUs [%] was made on a
starved machine, whatever the world's loop saw (quiet runs lose about 1 % or less)."""
RERUNS = 2
"""A process-flown scenario that failed on a starved machine is made again at most this many
times (deploy/faults/rerun.py); a pass stands, starved or not (a re-run of a pass could only
replace a result made under worse conditions with another made in the same storm)."""
QUIET_WAIT_S = 60.0
"""Before a re-run, wait up to this long [s] for the machine to be quiet again (a storm can
last minutes: a re-run made at once would meet the same one).  Quiet: QUIET_PROBE_S of 1 ms
sleeps oversleep by at most QUIET_OVERSLEEP_P99_MS at the 99th percentile, none by more than
10 ms, and the hypervisor takes less than QUIET_STEAL_PCT of the CPUs meanwhile."""
QUIET_PROBE_S = 2.0
QUIET_OVERSLEEP_P99_MS = 1.0
QUIET_STEAL_PCT = 5.0
BASE_OVERRIDES: dict[str, str] = {
    "fleet.kappa": "1.0",
    "fleet.alpha": "0.5",
    "vehicles.model": '"single_integrator"',
    "initial.radius_min": "1.2",
    "initial.radius_max": "2.0",
}
LINKS = ("cloud", "mocap", "bearing", "command", "mavlink")
SEED = 18
"""Default seed: its start has no two agents within 0.55 rad of bearing of each other.  (With
seed 1 agents 4 and 5 start 0.01 rad apart and, under timing noise, sometimes swap order and
settle in the m = 2 formation, a run-to-run difference that would mask the faults.)"""
