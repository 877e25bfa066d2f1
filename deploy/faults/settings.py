"""Constants of the fault suite: the fleet, the mission's timing, tolerances and the seed."""

from __future__ import annotations

N = 5
MISSION_S = 25.0  # mission time of every run [s]
FAULT_T = 8.0  # when a timed fault starts [s]; the baseline is formed within 10 % by ~6 s
RECOVERY_MISSION_S = 30.0  # the partition scenarios: time for the ring to re-spread [s]
TAIL_S = 5.0  # the formation is judged over the last TAIL_S of the mission [s]
TOL = 0.10  # formation tolerance, fraction of D* and of 2π/N
LOOSE = 0.30  # the looser tolerance of a fleet flying through a lossy, late radio link
NOISY = 0.20  # under 1 cm mocap noise: neighbours' x_hat 0.2 m apart make 16 % of 2pi/5
ACK_MARGIN_S = 0.1  # scheduling slack added to the request timeout when reading acks [s]
# a run was made on a starved machine if its world ticks were late by more than this on
# average [ms], more than this fraction of them a whole tick late, or the hypervisor took at
# least this share of the CPUs [%]
STALL_LATE_MEAN_MS = 3.0
STALL_OVERRUN_FRACTION = 0.02
STALL_STEAL_PCT = 10.0
RERUNS = 2  # a process-flown scenario that failed on a starved machine is made again so often
# before a re-run, wait up to QUIET_WAIT_S [s] for QUIET_PROBE_S [s] of 1 ms sleeps with a p99
# oversleep of at most QUIET_OVERSLEEP_P99_MS, none over 10 ms, less than QUIET_STEAL_PCT stolen
QUIET_WAIT_S = 60.0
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
SEED = 18  # no two agents start within 0.55 rad of bearing (swaps would mask the faults)
