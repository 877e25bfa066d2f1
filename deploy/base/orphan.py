"""A child of ``circumnav up`` dies with it: ``PR_SET_PDEATHSIG`` set by the child itself.

The launcher puts its PID in :data:`LAUNCHER_PID_ENV` of every child's environment; each
role's entry point calls :func:`die_with_launcher` first thing (after ``exec``: a
``preexec_fn`` may deadlock in a parent that runs threads, as the launcher's Zenoh session
does).  The signal follows the thread that forked the child, so the launcher forks from its
main thread; the lifeline's reaper (:mod:`deploy.launch.lifeline`) covers the rest.
"""

from __future__ import annotations

import ctypes
import os
import signal
from collections.abc import Mapping
from typing import Final

LAUNCHER_PID_ENV: Final = "CIRCUMNAV_LAUNCHER_PID"
PR_SET_PDEATHSIG: Final = 1


def die_with_launcher(environ: Mapping[str, str] = os.environ) -> bool:
    """Ask for SIGKILL when the launcher named in ``environ`` ends; exit at once if it has
    already ended (the race before the call).  False (nothing done) outside a launcher."""
    text = environ.get(LAUNCHER_PID_ENV, "")
    if not text.isdigit():
        return False
    prctl = ctypes.CDLL(None, use_errno=True).prctl
    if prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        return False
    if os.getppid() != int(text):
        os._exit(1)
    return True
