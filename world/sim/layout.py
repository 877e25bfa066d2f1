"""The arrays the Section VII-A kernel (``world.sim.kernel``) and its caller
(``world.sim.fast``) share: the rules' codes, a run's stats, the access log's columns and the
scratch per agent."""

import math

TWO_PI = 2.0 * math.pi
RULE_A, RULE_B = 0, 1
STATS = 11
"""Entries of a run's stats: t_c, accesses before t_c, after, measurements, dwell binds,
shortest interval, events, final max |β_i - 2πm/N|, final winding m, initial winding, waves."""
LOG_COLUMNS = 4
"""An access in the log: t, agent (1-based), β̂, τ_next."""
WORK_PER_AGENT, WORK_EXTRA = 13, 3
"""Float64 scratch of a run of N agents: WORK_PER_AGENT N + WORK_EXTRA."""
