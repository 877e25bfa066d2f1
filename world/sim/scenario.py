"""A simulated scenario; its initial conditions come from a ``numpy.random.Generator`` the
caller seeds, so a run is a function of (scenario, seed)."""

import math
from dataclasses import dataclass
from typing import Literal, get_args

from agent.core.geometry import Vec
from agent.core.params import ControlParams
from deploy.base.starts import off_circle_positions, on_circle_angles, positions_from_angles  # noqa: F401

T0Policy = Literal["snapshot", "sequential"]
FirstAccesses = Literal["in_turn", "at_once"]
T0Omega = Literal["alpha", "alpha_beta"]
CHOICES = {
    "t0": get_args(T0Policy),
    "first_accesses": get_args(FirstAccesses),
    "t0_omega": get_args(T0Omega),
}


@dataclass(frozen=True, slots=True)
class Scenario:
    """One run's set-up: the parameters, the target x [m], y_i(0) [m], the horizon T [s].

    ``t0``: every agent writes its initial row before any reads (``"snapshot"``) or the cloud
    starts empty (``"sequential"``).  ``first_accesses``: the t = 0 accesses in index order,
    each reading the uploads before it, or all at once.  ``t0_omega``: the snapshot rows' ω, κα
    or κ(α + β_j(0)).  ``download_age`` [s]: how old the neighbour's row is at each download.
    """

    params: ControlParams
    target: Vec
    initial: tuple[Vec, ...]
    horizon: float = 25.0
    t0: T0Policy = "snapshot"
    download_age: float = 0.0
    first_accesses: FirstAccesses = "in_turn"
    t0_omega: T0Omega = "alpha"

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
        for name, allowed in CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} = {getattr(self, name)!r}: expected one of {allowed}")
