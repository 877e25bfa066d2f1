"""A process-flown scenario that failed on a starved machine is made again once the machine is
quiet, at most ``RERUNS`` times: an unscheduled vehicle flies straight on and leaves the circle,
so such a failure proves nothing; a pass stands (docs/FAULTS.md, "A starved machine")."""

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


def again_while(
    attempt: Callable[[Path], T],
    why_again: Callable[[T], str | None],
    where: Callable[[int], Path],
    reruns: int = RERUNS,
    wait: Callable[[], str] = wait_for_quiet,
) -> tuple[T, list[tuple[str, str]]]:
    """``attempt(where(k))``, after ``wait()`` for k > 0, while ``why_again`` names a reason, at
    most ``reruns`` times more; the last result and (reason, what the wait found) per earlier."""
    made = attempt(where(0))
    earlier: list[tuple[str, str]] = []
    for k in range(1, reruns + 1):
        why = why_again(made)
        if why is None:
            break
        earlier.append((why, wait()))
        made = attempt(where(k))
    return made, earlier


def until_judged(
    attempt: Callable[[Path], T],
    row_of: Callable[[T], FaultResult],
    out: Path,
    reruns: int = RERUNS,
    wait: Callable[[], str] = wait_for_quiet,
) -> tuple[T, FaultResult, str]:
    """``attempt(out)``, then ``attempt(out / "rerunK")``, until its row (``row_of``) did not fail
    on a starved machine; the last result, its row (covering every attempt) and the note on the
    earlier attempts ("" if none)."""
    rows: list[FaultResult] = []

    def judged(o: Path) -> T:
        made = attempt(o)
        rows.append(row_of(made))
        return made

    def why_again(_: T) -> str | None:
        row = rows[-1]
        if row.outcome != "fail" or not row.stalls:
            return None
        failed = ", ".join(c.name for c in row.failed())
        return f"failed {failed} on a starved machine ({'; '.join(row.stalls)})"

    made, earlier = again_while(
        judged, why_again, lambda k: out / f"rerun{k}" if k else out, reruns, wait
    )
    if not earlier:
        return made, rows[-1], ""
    note = f"made {len(earlier) + 1}x: " + "; ".join(
        f"attempt {k} {why}, the next waited: {waited}"
        for k, (why, waited) in enumerate(earlier, start=1)
    )
    notes = f"{rows[-1].notes}; {note}" if rows[-1].notes else note
    return made, replace(rows[-1], notes=notes, wall_s=sum(r.wall_s for r in rows)), note


def made_again_if_starved(scenario: Scenario) -> Scenario:
    """``scenario`` under :func:`until_judged`."""

    @functools.wraps(scenario)
    def judged(seed: int, out: Path, base: RunRecord) -> FaultResult:
        _, row, _ = until_judged(lambda o: scenario(seed, o, base), lambda r: r, out)
        return row

    return judged
