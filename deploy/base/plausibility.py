"""Plausibility at the boundaries: could the fleet have sent this row, pose or command?

Pure (the receiver's clock is an argument).  The wire schema (:mod:`deploy.base.wire`) already
refuses what no message can be (non-finite numbers, a φ̂ that is not a unit vector); these
checks refuse what a well-formed message of this fleet cannot be.  Each returns None or a
:class:`Refusal` whose ``reason`` names the counter and whose ``detail`` names the field, its
value and what was expected; :class:`Refusals` counts them by reason and says when to log.

The bound on ω.  (8a) sets ω_{i,k} = κ(α + β̂_{i,k}) with β̂ = ∠(·, ·) ∈ [0, 2π) by (12), so
0 < κα ≤ ω < κ(α + 2π).  Rule C holds b_i = (β̂ + η b_j)/(1 + η) (C0) with b_j = ω_{j,h}/κ − α
(C1) read from the neighbour's row: if that row's ω is within the bound, b_j < 2π and so is the
convex combination b_i; the rows the cloud accepts start at ω = κα and are checked one by one,
so Rule C stays within κ(α + 2π) too, and b_j > −α keeps its ω > κα/(1 + η) > 0.  The separation
guard and a held vehicle upload ω = 0, and the guard's unwrapped β̂ < 0 only occurs while it
holds.  Every ω the controller uploads therefore lies in [0, κ(α + 2π)] (:func:`omega_max`).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Final

from agent.core.geometry import TWO_PI
from agent.core.row import CloudRow
from deploy.base.messages import Pose, VelocityCommand

REASONS: Final = (
    "future_tau",  # a row's τ ahead of the receiver's clock by more than the skew
    "tau_next_before_tau",  # a row's τ_next < τ
    "omega_range",  # a row's ω outside [0, κ(α + 2π)]
    "not_unit",  # a row's φ̂ not a unit vector (the wire checks it too)
    "future_pose",  # a pose's t ahead of the receiver's clock by more than the skew
    "future_command",  # a command's t or pose_t ahead of the receiver's clock
    "too_fast",  # a command's |(vx, vy, vz)| above the speed limit and its margin
)
OMEGA_REL_TOL: Final = 1e-9  # round-off allowed above κ(α + 2π), relative
UNIT_TOL: Final = 1e-6  # on | ‖φ̂‖ − 1 |, as the wire schema's


@dataclass(frozen=True, slots=True)
class Refusal:
    """Why a message was refused: ``reason`` one of :data:`REASONS` (the counter), ``detail``
    the field, its value and what was expected."""

    reason: str
    detail: str

    def __str__(self) -> str:
        return f"{self.reason}: {self.detail}"


def omega_max(kappa: float, alpha: float) -> float:
    """κ(α + 2π) [rad/s]: the largest ω (8a) allows (the module's docstring), with round-off."""
    return kappa * (alpha + TWO_PI) * (1.0 + OMEGA_REL_TOL)


def speed_limit(v_max: float, margin: float, u_max: float = 0.0) -> float:
    """(1 + ``margin``) · max(``v_max``, ``u_max``) [m/s]: the fastest command a radio passes
    on.  ``u_max`` = D* κ(α + 2π) is the fastest (8b) asks for; a command between ``v_max`` and
    it is honest (the vehicle saturates it), so refusing it would stop honest agents.  The
    margin also covers what the shell adds to (8b): the lead correction √(1 + (τ_lead ω)²) on
    the circle and the altitude hold's vertical speed."""
    return (1.0 + margin) * max(v_max, u_max)


def _ahead(field: str, t: float, now: float, max_skew: float) -> str | None:
    if t - now <= max_skew:
        return None
    return (
        f"{field} = {t!r} s is {t - now:.3g} s ahead of the receiver's clock (t = {now:.3f} s); "
        f"expected at most plausibility.max_skew_s = {max_skew!r} s ahead"
    )


def row_refusal(
    row: CloudRow, now: float | None, max_skew: float, omega_hi: float
) -> Refusal | None:
    """A row (Table I) of agent ``row.agent``: τ at most ``max_skew`` [s] ahead of ``now``
    (the receiver's mission time; None: no clock, not checked), τ_next ≥ τ, ω within
    [0, ``omega_hi``] (:func:`omega_max`), φ̂ a unit vector."""
    who = f"row of agent {row.agent}: "
    if now is not None and (why := _ahead("tau", row.tau, now, max_skew)) is not None:
        return Refusal("future_tau", who + why)
    if not row.tau_next >= row.tau:
        detail = f"tau_next = {row.tau_next!r} s is before tau = {row.tau!r} s; expected >= tau"
        return Refusal("tau_next_before_tau", who + detail)
    if not 0.0 <= row.omega <= omega_hi:
        detail = f"omega = {row.omega!r} rad/s; expected 0 <= omega <= kappa(alpha + 2pi)"
        return Refusal("omega_range", who + detail + f" = {omega_hi:.6g} rad/s")
    norm = math.hypot(*row.phi_hat)
    if not abs(norm - 1.0) <= UNIT_TOL:
        detail = f"phi_hat = {row.phi_hat!r} has norm {norm!r}; expected a unit vector"
        return Refusal("not_unit", who + detail)
    return None


def pose_refusal(pose: Pose, now: float, max_skew: float) -> Refusal | None:
    """A mocap pose: its capture time at most ``max_skew`` [s] ahead of ``now``."""
    why = _ahead("t", pose.t, now, max_skew)
    return None if why is None else Refusal("future_pose", f"pose of agent {pose.agent}: {why}")


def command_refusal(
    cmd: VelocityCommand, now: float, max_skew: float, v_limit: float
) -> Refusal | None:
    """A velocity command: ``t`` and ``pose_t`` at most ``max_skew`` [s] ahead of ``now``,
    its speed ‖(vx, vy, vz)‖ at most ``v_limit`` [m/s] (:func:`speed_limit`)."""
    who = f"command of agent {cmd.agent}: "
    for field, t in (("t", cmd.t), ("pose_t", cmd.pose_t)):
        if (why := _ahead(field, t, now, max_skew)) is not None:
            return Refusal("future_command", who + why)
    speed = math.sqrt(cmd.vx * cmd.vx + cmd.vy * cmd.vy + cmd.vz * cmd.vz)
    if speed > v_limit:
        detail = (
            f"|(vx, vy, vz)| = {speed:.6g} m/s (vx = {cmd.vx!r}, vy = {cmd.vy!r}, "
            f"vz = {cmd.vz!r}); expected at most (1 + plausibility.speed_margin) * "
            f"max(vehicles.v_max, D* kappa (alpha + 2pi)) = {v_limit:.6g} m/s"
        )
        return Refusal("too_fast", who + detail)
    return None


class Refusals:
    """The refusals of one receiver, counted by reason; :meth:`add` returns a line to log for
    the first refusal and then at most one every ``period`` [s] of the caller's clock, with
    how many were refused since the last line."""

    def __init__(self, period: float = 1.0) -> None:
        self.period = period
        self.counts: Counter[str] = Counter()
        self._next_log = -math.inf
        self._unlogged = 0

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def add(self, now: float, refusal: Refusal) -> str | None:
        """Count ``refusal`` at ``now`` [s]; the line to log, or None (rate-limited)."""
        self.counts[refusal.reason] += 1
        self._unlogged += 1
        if now < self._next_log:
            return None
        more = self._unlogged - 1
        self._unlogged, self._next_log = 0, now + self.period
        tail = f" (and {more} more refused since the last report)" if more else ""
        return f"refused {refusal}{tail}"

    def as_dict(self) -> dict[str, int]:
        """The count of every reason that occurred."""
        return dict(self.counts)
