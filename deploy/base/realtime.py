"""Real-time scheduling for the relays on every pose's way to its setpoint (the world, the
radio bridges): under ``SCHED_FIFO`` the agents they wake never preempt them mid-frame.

:func:`apply` is called first thing in a process, so that Zenoh's threads inherit the policy;
without the right (``CAP_SYS_NICE`` or an ``RLIMIT_RTPRIO``) the process warns and runs on.
"""

from __future__ import annotations

import os
import sys
from typing import Final

FIFO: Final = "fifo"
OTHER: Final = "other"


def apply(priority: int, who: str) -> str:
    """Run the calling thread and the threads it starts under ``SCHED_FIFO`` at ``priority``
    (1..99; 0: leave the scheduler alone); the policy in effect.  A refusal is a warning."""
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
