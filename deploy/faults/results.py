"""The results of the fault suite: checks, rows and the table."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True, slots=True)
class Check:
    """One assertion of a scenario: its name, whether it held, and the numbers behind it."""

    name: str
    ok: bool
    detail: str


@dataclass(frozen=True, slots=True)
class FaultResult:
    """One row of the fault table: ``outcome`` is "pass" (every check held), "fail" or "skip";
    ``recovery_s`` [s] is NaN where it does not apply; ``extra_accesses`` is the fleet's cloud
    accesses minus the baseline's (None: no fleet run); ``data_lost`` counts acknowledged rows
    lost (must be 0); ``stalls`` why each run on a starved machine does not count; ``run`` how
    the fleet flew ("processes" or "virtual")."""

    fault: str
    parameters: str
    outcome: str
    recovery_s: float
    extra_accesses: int | None
    data_lost: int
    notes: str
    checks: tuple[Check, ...] = ()
    wall_s: float = 0.0
    run_dir: str = ""
    stalls: tuple[str, ...] = ()
    run: str = "processes"

    @classmethod
    def plain(cls, fault: str, params: str, notes: str, start: float, **kw: Any) -> FaultResult:
        """A row without a fleet run begun at ``start`` [monotonic s]; skipped if no checks."""
        outcome = outcome_of(kw["checks"]) if kw.get("checks") else "skip"
        wall = time.monotonic() - start
        return cls(fault, params, outcome, math.nan, None, 0, notes, wall_s=wall, **kw)

    def check(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(f"{self.fault}: no check named {name!r} ({[c.name for c in self.checks]})")

    def failed(self) -> list[Check]:
        return [c for c in self.checks if not c.ok]


def outcome_of(checks: Sequence[Check]) -> str:
    return "pass" if checks and all(c.ok for c in checks) else "fail"
