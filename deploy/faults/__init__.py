"""The network-fault suite: scenarios, their runner and the results table (``circumnav faults``).

The package: :mod:`.settings` (constants), :mod:`.results` (checks and rows), :mod:`.analysis`
(pure, unit-tested), :mod:`.runner` (side session, fleet runner), :mod:`.virtual` (the fleet
on a virtual clock), :mod:`.checks` (shared checks), the scenarios in :mod:`.cloud_agents`,
:mod:`.vehicles` and :mod:`.configs`, and :mod:`.suite`.  Every public name is re-exported here.

Each scenario injects one fault and returns one :class:`FaultResult` row: the fault, how its
fleet flew, its parameters, pass/fail, the recovery time, the extra cloud accesses against a
baseline flown the same way without the fault (same seed, same initial positions), the
acknowledged rows lost (must be 0) and notes.  The faults that only need link models (cloud
loss and bursts, radio loss, mocap noise and gaps, clock offsets) fly the real agent shells,
Table I, vehicle, mocap, sensor and link models in one process on a virtual clock
(:mod:`deploy.faults.virtual`: seconds of CPU, a function of the config and the seed); the
ones that need real processes (kills and restarts, network namespaces, the radio cut, bad
configurations, a missing vehicle) fly the whole fleet as OS processes on loopback
(:class:`deploy.launch.up.Fleet`), with one fault-free process flight as their baseline.  A
scenario is a function ``f(seed, out, base) -> FaultResult``; ``base`` is the baseline
:class:`RunRecord` (run once, shared), ``out`` the folder that receives the run folders.

Definitions (N = 5, κ = 1, α = 0.5, single-integrator vehicles, start radius 1.2-2.0 m):

* *formation*: over the last ``TAIL_S`` seconds of the mission, the distance errors
  ``|‖y_i − x‖ − D*|`` are below ``tol·D*`` and the angle errors ``|β_i − 2π/N|`` below
  ``tol·2π/N`` (``tol`` = ``TOL`` = 10 % as in ``tests/integration/test_fleet_mission.py``;
  looser where a scenario says so), from the motion-capture poses the observer saw, applied
  to the 90th percentile over the window of each sample's worst error: a scheduling stall of
  a loaded machine moves every vehicle off the circle together for 0.1-0.5 s;
* *recovery time*: from the end of the fault to the first in-tolerance sample from which
  every 1 s window to the end has >= 80 % of its samples within tolerance (0 if it never
  left);
* *acknowledged upload*: an upload the agent itself saw acknowledged.  The agent publishes an
  ``access`` event for each new row (its ``t`` is the row's τ) and a ``timeout`` event
  "cloud upload; re-sending" for each unacknowledged attempt; an attempt that was neither
  timed out nor cut short (by the next access, a kill or the stop) before its deadline
  ``request_timeout_s`` (+ ``ACK_MARGIN_S`` of scheduling slack) was acknowledged
  (:func:`acked_uploads`).  *Data lost* counts agents whose final row in the cloud (its
  SQLite file; Table I itself in a virtual run) is older than their last acknowledged
  upload, or differs from what the agent announced for that τ (:func:`row_problems`).

Pure helpers (no clock, socket or process) come first and are unit-tested; then the run
machinery (a side Zenoh session, the fleet runner, the virtual fleet, network namespaces),
the scenarios, and the suite with its command line.  ``python -m deploy.faults netns-exec NS
MODULE ARGS...`` is the small exec wrapper that starts a process inside network namespace
``NS``.
"""

from __future__ import annotations

from deploy.faults.analysis import (  # noqa: F401
    AccessInfo,
    Series,
    acked_uploads,
    angular_rate,
    estimate_offset,
    first_below,
    first_still,
    fmt,
    format_table,
    in_tolerance,
    parse_access,
    recovery_time,
    row_problems,
    speeds,
    window_errors,
)
from deploy.faults.checks import (  # noqa: F401
    acked_by_agent,
    converge_time,
    data_check,
    finish,
    formation_check,
    formation_diagnosis,
    link_totals,
    process_check,
    run_kind,
    timeouts,
)
from deploy.faults.cloud_agents import (  # noqa: F401
    Netns,
    NetnsError,
    NetnsFleet,
    access_window,
    agent_netns,
    agent_partition,
    agent_restart,
    baseline_row,
    cloud_burst,
    cloud_kill,
    cloud_loss,
    longest_blind,
    netns_capability,
    off_plan,
    ride_out,
    ride_out_check,
    run_baseline,
    run_virtual_baseline,
    set_link,
    still_check,
    veth_namespace,
)
from deploy.faults.configs import (  # noqa: F401
    BAD_CONFIGS,
    bad_config,
    missing_vehicle,
    run_up,
)
from deploy.faults.rerun import (  # noqa: F401
    Scenario,
    again_while,
    made_again_if_starved,
    until_judged,
)
from deploy.faults.results import (  # noqa: F401
    Check,
    FaultResult,
    outcome_of,
)
from deploy.faults.runner import (  # noqa: F401
    Action,
    Probe,
    RunRecord,
    cloud_db,
    fault_config,
    kill,
    machine_stall,
    read_rows,
    restart,
    run_fleet,
    starved,
    steal_s,
    stolen_pct,
    wait_for_quiet,
    write_csv,
)
from deploy.faults.settings import (  # noqa: F401
    ACK_MARGIN_S,
    BASE_OVERRIDES,
    FAULT_T,
    LINKS,
    LOOSE,
    MISSION_S,
    NOISY,
    QUIET_STEAL_PCT,
    QUIET_WAIT_S,
    RERUNS,
    SEED,
    STALL_LATE_MEAN_MS,
    STALL_OVERRUN_FRACTION,
    STALL_STEAL_PCT,
    TAIL_S,
    TOL,
    N,
)
from deploy.faults.suite import (  # noqa: F401
    BASELINES,
    BEGIN,
    END,
    SCENARIOS,
    main,
    run_suite,
    table_block,
    write_doc,
)
from deploy.faults.vehicles import (  # noqa: F401
    OFFSETS,
    Angles,
    beta_bias,
    clock_offset,
    mocap,
    offsets_of,
    radio_cut,
    radio_loss,
    world_vehicle,
)
from deploy.faults.virtual import (  # noqa: F401
    HOP_S,
    EventHeap,
    Seen,
    VirtualFleet,
    make_shell,
    run_virtual,
)
