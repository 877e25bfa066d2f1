"""A scenario that failed on a starved machine is made again.

The fault suite's tolerances are physical: a vehicle whose radio or agent is not scheduled
flies straight on its last command and leaves the circle.  On a machine whose hypervisor takes
a quarter of the CPUs (CI storms, FAULTS.md §15) that can fail a run whose fault the fleet
handled.  Such a failure proves nothing either way, so the scenario is made again once the
machine is quiet (:func:`deploy.faults.runner.wait_for_quiet`), at most ``RERUNS`` times:

- a pass stands, starved or not (the run met the tolerance under the worse conditions);
- a failure on a machine that kept up stands at once;
- the row kept says how many attempts were made and why, and which of its runs were starved.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TypeVar

from deploy.faults.results import FaultResult
from deploy.faults.runner import RunRecord, wait_for_quiet
from deploy.faults.settings import RERUNS

T = TypeVar("T")
Scenario = Callable[[int, Path, RunRecord], FaultResult]


def until_judged(
    attempt: Callable[[Path], T],
    row_of: Callable[[T], FaultResult],
    out: Path,
    reruns: int = RERUNS,
    wait: Callable[[], str] = wait_for_quiet,
) -> tuple[T, FaultResult, str]:
    """Make ``attempt(out)`` (then ``attempt(out / "rerunK")``) until its row (``row_of``)
    did not fail on a starved machine, at most ``reruns`` times more, each after ``wait``.
    Returns what the last attempt made, its row (its notes and wall clock time covering the
    attempts), and the note on the earlier attempts ("" if there were none)."""
    made = attempt(out)
    row = row_of(made)
    wall, earlier = row.wall_s, []
    for k in range(1, reruns + 1):
        if row.outcome != "fail" or not row.stalls:
            break
        failed = ", ".join(c.name for c in row.failed())
        waited = wait()
        earlier.append(f"attempt {k} failed {failed} on a starved machine "
                       f"({'; '.join(row.stalls)}), the next waited: {waited}")
        made = attempt(out / f"rerun{k}")
        row = row_of(made)
        wall += row.wall_s
    note = f"made {len(earlier) + 1}x: " + "; ".join(earlier) if earlier else ""
    if note:
        row = replace(row, notes=f"{row.notes}; {note}" if row.notes else note, wall_s=wall)
    return made, row, note


def made_again_if_starved(scenario: Scenario) -> Scenario:
    """``scenario`` under :func:`until_judged`: a failure on a starved machine is made again
    (in ``out/rerunK``)."""

    @functools.wraps(scenario)
    def judged(seed: int, out: Path, base: RunRecord) -> FaultResult:
        _, row, _ = until_judged(lambda o: scenario(seed, o, base), lambda r: r, out)
        return row

    return judged
