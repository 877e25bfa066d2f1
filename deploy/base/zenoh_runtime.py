"""How many threads Zenoh runs in each process (``zenoh.runtime``), chosen before its first
session.

Zenoh runs its work on five tokio runtimes (``app``, ``acc``, ``tx``, ``rx`` with two workers,
``net``), sized by the ``ZENOH_RUNTIME`` environment variable, which it reads once, when the
first of them starts (zenoh-runtime, ``ZENOH_RUNTIME_ENV``). A message through a process then
crosses several threads: an ``rx`` worker reads it and runs the callback, the ``tx`` worker
writes what the callback published. On two shared cores every such hand-over is a wake-up, and
measured here they cost more than the work (docs/RUNTIME.md, "One Zenoh thread per process"):

* ``"single"`` (the default): every runtime handed over to ``app`` with one worker -- one
  Zenoh thread per process;
* ``"pools"``: Zenoh's own sizes.

A ``ZENOH_RUNTIME`` set in the environment by the user wins over both (and is reported as
``"environment"``). The variable this module sets for its own process is not passed on to the
processes it starts (:func:`child_environ`), so that each child applies its own choice.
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
    """Apply ``shape`` to this process unless a runtime is already chosen; returns the one in
    force: ``shape``, an earlier choice (Zenoh reads the variable once), or ``"environment"``.
    Call it before the process's first Zenoh session (:func:`deploy.base.session.open_session`
    calls it with the default)."""
    global _chosen, _ours
    if shape not in SHAPES:
        raise ValueError(
            f"zenoh.runtime = {shape!r}: expected one of {', '.join(map(repr, SHAPES))}"
        )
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


def chosen() -> str | None:
    """The runtime in force in this process (None before :func:`select`)."""
    return _chosen


def child_environ(env: Mapping[str, str]) -> dict[str, str]:
    """``env`` for a child process, without the ``ZENOH_RUNTIME`` this module set (a user's
    own setting is passed on)."""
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
