"""A simulated scenario: the fleet's parameters, the target, the initial positions, the horizon.

Initial conditions are drawn from an explicit ``numpy.random.Generator`` seeded by the caller, so
a run is a function of (scenario, seed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from agent.core.geometry import Vec
from agent.core.params import ControlParams
from deploy.base.starts import (  # noqa: F401  (re-exported for the simulator)
    off_circle_positions,
    on_circle_angles,
    positions_from_angles,
)

T0Policy = Literal["snapshot", "sequential"]
FirstAccesses = Literal["in_turn", "at_once"]
T0Omega = Literal["alpha", "alpha_beta"]


@dataclass(frozen=True, slots=True)
class Scenario:
    """One run's set-up.

    Attributes:
        params: the controller's parameters (shared by every agent).
        target: x [m].
        initial: y_i(0), i = 1..N [m].
        horizon: T [s].
        t0: what the cloud holds at t = 0.  ``"snapshot"`` (default): every agent measures and
            writes its initial row (τ = 0, φ̂_i(0), κα, τ_next = 0) before any agent reads, then all
            access at t = 0 in index order, so every first β̂ is exact.  ``"sequential"``: the cloud
            starts empty and the t = 0 accesses run in index order; an agent whose neighbour has
            not written yet gets "no row" and retries after ``params.no_row_retry``.
        first_accesses: how the N accesses at t = 0 see each other.  ``"in_turn"`` (default):
            in index order, each reading the uploads of the agents before it; ``"at_once"``:
            every one reads the cloud as it was before any of them.
        t0_omega: the ω the snapshot rows carry.  ``"alpha"`` (default): κα, what an agent
            that has not accessed yet flies; ``"alpha_beta"``: κ(α + β_j(0)), the speed (8a)
            would give it with the exact angle.
        download_age: every download returns the neighbour's row as the cloud held it this
            long before the access [s] (a link delay: the row may miss the latest upload).
    """

    params: ControlParams
    target: Vec
    initial: tuple[Vec, ...]
    horizon: float = 25.0
    t0: T0Policy = "snapshot"
    download_age: float = 0.0
    first_accesses: FirstAccesses = "in_turn"
    t0_omega: T0Omega = "alpha"
    label: str = field(default="")

    def __post_init__(self) -> None:
        if len(self.initial) != self.params.n:
            raise ValueError(
                f"initial: {len(self.initial)} positions given, expected n = {self.params.n}"
            )
        for k, y in enumerate(self.initial):
            if math.hypot(y[0] - self.target[0], y[1] - self.target[1]) == 0.0:
                raise ValueError(f"initial[{k}] = {y}: coincides with the target (Assumption 1)")
        if not (math.isfinite(self.horizon) and self.horizon > 0):
            raise ValueError(f"horizon = {self.horizon!r}: expected a number > 0")
        if not (math.isfinite(self.download_age) and self.download_age >= 0):
            raise ValueError(f"download_age = {self.download_age!r}: expected a number >= 0")
        if self.t0 not in ("snapshot", "sequential"):
            raise ValueError(f"t0 = {self.t0!r}: expected 'snapshot' or 'sequential'")
        if self.first_accesses not in ("in_turn", "at_once"):
            raise ValueError(
                f"first_accesses = {self.first_accesses!r}: expected 'in_turn' or 'at_once'"
            )
        if self.t0_omega not in ("alpha", "alpha_beta"):
            raise ValueError(f"t0_omega = {self.t0_omega!r}: expected 'alpha' or 'alpha_beta'")
