"""A simulated scenario; its initial conditions come from a ``numpy.random.Generator`` the
caller seeds, so a run is a function of (scenario, seed).  Agents may leave and join the ring
at given times (:class:`Leave`, :class:`Join`; docs/MEMBERSHIP.md)."""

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
class Leave:
    """Agent ``agent`` (1-based) leaves at ``t`` [s]: its vehicle is taken out of the plane, and
    the cloud's ring drops it ``Scenario.grace`` later."""

    t: float
    agent: int


@dataclass(frozen=True, slots=True)
class Join:
    """Agent ``agent`` comes back at ``t`` [s] at ``position``: a point [m, world frame],
    ``None`` (where it left) or ``"gap"`` (on the circle of radius D*, halfway between the
    agents in the plane before and after it by index, so the ring's order holds); a restarted
    agent that measures and is let into the ring at once."""

    t: float
    agent: int
    position: Vec | Literal["gap"] | None = None


MembershipEvent = Leave | Join


@dataclass(frozen=True, slots=True)
class Scenario:
    """One run's set-up: the parameters, the target x [m], y_i(0) [m], the horizon T [s].

    ``t0``: every agent writes its initial row before any reads (``"snapshot"``) or the cloud
    starts empty (``"sequential"``).  ``first_accesses``: the t = 0 accesses in index order,
    each reading the uploads before it, or all at once.  ``t0_omega``: the snapshot rows' ω, κα
    or κ(α + β_j(0)).  ``download_age`` [s]: how old the neighbour's row is at each download.
    ``membership``: leaves and joins in time order; ``grace`` [s]: how long after a leave the
    cloud's ring drops the agent (``membership.grace_s`` of the fleet config).
    """

    params: ControlParams
    target: Vec
    initial: tuple[Vec, ...]
    horizon: float = 25.0
    t0: T0Policy = "snapshot"
    download_age: float = 0.0
    first_accesses: FirstAccesses = "in_turn"
    t0_omega: T0Omega = "alpha"
    membership: tuple[MembershipEvent, ...] = ()
    grace: float = 3.0

    def __post_init__(self) -> None:
        if len(self.initial) != self.params.n:
            raise ValueError(
                f"initial: {len(self.initial)} positions given, expected n = {self.params.n}"
            )
        for k, y in enumerate(self.initial):
            if math.hypot(y[0] - self.target[0], y[1] - self.target[1]) == 0.0:
                raise ValueError(f"initial[{k}] = {y}: coincides with the target (Assumption 1)")
        for name, bound in (("horizon", ">"), ("download_age", ">="), ("grace", ">=")):
            v = getattr(self, name)
            if not (math.isfinite(v) and (v > 0 if bound == ">" else v >= 0)):
                raise ValueError(f"{name} = {v!r}: expected a number {bound} 0")
        for name, allowed in CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} = {getattr(self, name)!r}: expected one of {allowed}")
        check_membership(self.membership, self.params.n, self.target)


def check_membership(events: tuple[MembershipEvent, ...], n: int, target: Vec) -> None:
    """Events in time order at t > 0; an agent leaves only while in the plane and joins only
    after it left; at least 2 agents stay in the plane."""
    present, t_prev = set(range(1, n + 1)), 0.0
    for k, ev in enumerate(events):
        where = f"membership[{k}] = {ev!r}"
        if not isinstance(ev, (Leave, Join)):
            raise ValueError(f"{where}: expected a Leave or a Join")
        if not (math.isfinite(ev.t) and ev.t > 0.0 and ev.t >= t_prev):
            raise ValueError(f"{where}: expected t > 0, in time order (previous t = {t_prev})")
        if not (isinstance(ev.agent, int) and 1 <= ev.agent <= n):
            raise ValueError(f"{where}: expected an agent in 1..{n}")
        if isinstance(ev, Leave):
            if ev.agent not in present:
                raise ValueError(f"{where}: agent {ev.agent} has left already")
            present.discard(ev.agent)
            if len(present) < 2:
                raise ValueError(f"{where}: expected at least 2 agents to stay in the plane")
        else:
            if ev.agent in present:
                raise ValueError(f"{where}: agent {ev.agent} has not left")
            y = ev.position
            if isinstance(y, str) and y != "gap":
                raise ValueError(f"{where}: expected a position (x, y), None or 'gap'")
            if isinstance(y, tuple) and math.hypot(y[0] - target[0], y[1] - target[1]) == 0.0:
                raise ValueError(f"{where}: the position coincides with the target")
            present.add(ev.agent)
        t_prev = ev.t
