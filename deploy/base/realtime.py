"""Real-time scheduling for the processes on every pose's way to its setpoint.

The world (mocap frames out, setpoints in) and the radio bridges (commands in, setpoints
out) relay the poses and commands of every agent.  Under the normal scheduler each message
they send wakes an agent that may preempt them, so the rest of a mocap frame, or of a turn's
setpoints, waits behind the agents it has woken.  Under ``SCHED_FIFO`` they are never
preempted by an ordinary process, and the agents fill the time they leave.

:func:`apply` is called first thing in a process: the threads started afterwards (Zenoh's)
inherit the policy.  Without the right (``CAP_SYS_NICE`` or an ``RLIMIT_RTPRIO``) the process
says so on stderr and runs on under the normal scheduler.
"""

from __future__ import annotations

import os
import sys
from typing import Final

FIFO: Final = "fifo"
OTHER: Final = "other"


def apply(priority: int, who: str) -> str:
    """Run the calling thread, and every thread it starts from now on, under ``SCHED_FIFO``
    at ``priority`` (1..99; 0: leave the scheduler alone).  Returns the policy in effect,
    :data:`FIFO` or :data:`OTHER`; a refusal is a warning on stderr naming ``who``."""
    if priority == 0:
        return OTHER
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        print(
            f"{who}: cannot run under SCHED_FIFO at priority {priority} ({exc.strerror}); "
            "running under the normal scheduler (grant CAP_SYS_NICE or an RLIMIT_RTPRIO, or "
            "set sched.fifo_priority = 0 to ask for nothing)",
            file=sys.stderr,
        )
        return OTHER
    return FIFO


def policy() -> str:
    """The calling thread's policy: :data:`FIFO`, or :data:`OTHER` for any other."""
    return FIFO if os.sched_getscheduler(0) == os.SCHED_FIFO else OTHER
