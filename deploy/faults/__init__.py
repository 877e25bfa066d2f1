"""The network-fault suite (``circumnav faults``): scenarios, their runner and the table.

Each scenario ``f(seed, out, base) -> FaultResult`` injects one fault and returns one row: how
its fleet flew, pass/fail, the recovery time, the cloud accesses beyond a baseline flown the
same way without the fault, and the acknowledged rows lost (must be 0).  Link-model faults fly
the real shells on a virtual clock (:mod:`.virtual`); kills, restarts, network namespaces, the
radio cut and start-up failures fly OS processes on loopback (:class:`deploy.launch.up.Fleet`).

* *formation*: over the last ``TAIL_S`` s, the 90th percentile of each sample's worst
  ``|‖y_i − x‖ − D*|`` below ``tol·D*`` and ``|β_i − 2π/N|`` below ``tol·2π/N`` (``TOL``);
* *recovery time*: from the fault's end to the first in-tolerance sample from which every 1 s
  window to the end has >= 80 % of its samples within tolerance;
* *acknowledged upload*: an attempt neither timed out nor cut short before
  ``request_timeout_s + ACK_MARGIN_S`` (:func:`acked_uploads`); *data lost* counts agents whose
  final cloud row is older than, or differs from, their last acknowledged upload.

``python -m deploy.faults netns-exec NS MODULE ARGS...`` starts a process inside namespace NS.
"""

from __future__ import annotations

# the public names other packages use (deploy.cli, tests/integration)
from deploy.faults.rerun import again_while  # noqa: F401
from deploy.faults.runner import starved, steal_s, stolen_pct, wait_for_quiet  # noqa: F401
from deploy.faults.suite import main  # noqa: F401
