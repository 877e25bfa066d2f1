"""How many threads Zenoh runs in each process (``zenoh.runtime``), chosen before its first
session through the ``ZENOH_RUNTIME`` variable that Zenoh reads once.

``"single"`` (the default) hands all five of Zenoh's tokio runtimes to one worker: on two
shared cores the thread hand-overs of a message cost more than its work.  ``"pools"``: Zenoh's
own sizes.  A ``ZENOH_RUNTIME`` set by the user wins (reported as ``"environment"``); the one
this module sets is not passed on to children (:func:`child_environ`).
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Mapping
from typing import Final

ENV: Final = "ZENOH_RUNTIME"
SHAPES: Final[dict[str, str | None]] = {
    "single": (
        "(app: (worker_threads: 1), acc: (handover: app), tx: (handover: app), "
        "rx: (handover: app), net: (handover: app))"
    ),
    "pools": None,
}
DEFAULT: Final = "single"

_chosen: str | None = None
_ours: str | None = None  # the value this module put in the environment, if any


def select(shape: str = DEFAULT) -> str:
    """Apply ``shape`` unless a runtime is already chosen (Zenoh reads the variable once);
    returns the one in force, or ``"environment"``.  Call it before the first session."""
    global _chosen, _ours
    if shape not in SHAPES:
        choices = ", ".join(map(repr, SHAPES))
        raise ValueError(f"zenoh.runtime = {shape!r}: expected one of {choices}")
    if _chosen is not None:
        return _chosen
    if ENV in os.environ:
        _chosen = "environment"
        return _chosen
    spec = SHAPES[shape]
    if spec is not None:
        os.environ[ENV] = spec
        _ours = spec
    _chosen = shape
    return _chosen


def child_environ(env: Mapping[str, str]) -> dict[str, str]:
    """``env`` for a child process, without the ``ZENOH_RUNTIME`` this module set."""
    out = dict(env)
    if _ours is not None and out.get(ENV) == _ours:
        del out[ENV]
    return out


def add_argument(parser: argparse.ArgumentParser) -> None:
    """``--zenoh-runtime`` for the processes started without a config (router, cloud)."""
    parser.add_argument(
        "--zenoh-runtime",
        choices=sorted(SHAPES),
        default=DEFAULT,
        help="Zenoh's threads in this process (zenoh.runtime of the config): single = one "
        "thread for all of Zenoh's work, pools = Zenoh's own thread pools; a ZENOH_RUNTIME "
        "in the environment wins (default: %(default)s)",
    )
