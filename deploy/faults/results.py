"""The results of the fault suite: checks, rows and the table."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

# =========================================================================== results


@dataclass(frozen=True, slots=True)
class Check:
    """One assertion of a scenario: its name, whether it held, and the numbers behind it."""

    name: str
    ok: bool
    detail: str


@dataclass(frozen=True, slots=True)
class FaultResult:
    """One row of the fault table.

    Attributes:
        fault: scenario name.
        parameters: the injected fault, in config terms.
        outcome: ``"pass"`` (every check held), ``"fail"`` or ``"skip"`` (not possible here).
        recovery_s: recovery time [s] (see the module docstring); NaN if not applicable.
        extra_accesses: cloud accesses of the fleet minus the baseline's (None: no fleet run).
        data_lost: acknowledged rows lost or corrupted (must be 0).
        notes: the key numbers, short.
        checks: every assertion made.
        wall_s: wall-clock duration of the scenario [s].
        run_dir: where its run folders are.
        stalls: why each of its fleet runs made on a starved machine does not count as a
            quiet machine's (:func:`deploy.faults.runner.machine_stall`), by run.
        run: how its fleet flew: ``"processes"`` (one OS process per part, on loopback),
            ``"virtual"`` (the same parts in one process on a virtual clock:
            :mod:`deploy.faults.virtual`) or ``"-"`` (no fleet).
    """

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

    def check(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(f"{self.fault}: no check named {name!r} ({[c.name for c in self.checks]})")

    def failed(self) -> list[Check]:
        return [c for c in self.checks if not c.ok]


def outcome_of(checks: Sequence[Check]) -> str:
    return "pass" if checks and all(c.ok for c in checks) else "fail"
