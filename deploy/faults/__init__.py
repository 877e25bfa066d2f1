"""The network-fault suite (``circumnav faults``): scenarios, their runner and the table.

Each scenario ``f(seed, out, base) -> FaultResult`` injects one fault and returns one row of
the table; link-model faults fly the real shells on a virtual clock (:mod:`.virtual`), the
others OS processes on loopback.  Definitions (formation, recovery time, data lost): docs/FAULTS.md.
``python -m deploy.faults netns-exec NS MODULE ARGS...`` starts a process inside namespace NS.
"""

from __future__ import annotations

# the public names other packages use (deploy.cli, tests/integration)
from deploy.faults.rerun import again_while  # noqa: F401
from deploy.faults.runner import starved, steal_s, stolen_pct, wait_for_quiet  # noqa: F401
from deploy.faults.suite import main  # noqa: F401
