"""The pose the law runs on under position setpoints with velocity feed-forward, and the
tracking error fed back outside the vehicle's loop (pure; not the paper).  Why, and the loop it
closes: docs/VEHICLES.md, layers 4 and 5 and "Wind".

:class:`IntegratedPose` is the integral of the law's own velocity (4), pulled toward the
measured pose with a time constant (a complementary filter: the measured pose below 1/T, the
law's integrator above) and never farther from it than a bound.  Bearings (9a) keep the measured
pose of their instant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agent.core.geometry import Vec


@dataclass(slots=True)
class IntegratedPose:
    """``time_constant`` T [s] of the pull toward the measured pose; ``max_offset`` [m]: the
    farthest the integrated pose may be from the measured one (what a held or lost command
    stream can make of it), which also bounds :meth:`correction` to ``max_offset / integral_time``;
    ``integral_time`` T_c [s] of the correction (0: none)."""

    time_constant: float
    max_offset: float
    integral_time: float = 0.0
    _t: float = math.nan
    _y: Vec = (0.0, 0.0)
    _u: Vec = (0.0, 0.0)
    _measured: Vec = (0.0, 0.0)

    def __post_init__(self) -> None:
        if not (self.time_constant > 0.0 and self.max_offset > 0.0):
            got = (self.time_constant, self.max_offset)
            raise ValueError(f"IntegratedPose(time_constant, max_offset) = {got}: expected > 0")
        if not self.integral_time >= 0.0:
            raise ValueError(f"IntegratedPose.integral_time = {self.integral_time}: expected >= 0")

    def at(self, t: float, measured: Vec) -> Vec:
        """The pose [m] at ``t`` [s]: the law's velocity held since the last call integrated,
        then pulled toward ``measured`` (the first call, or after :meth:`reset`: ``measured``)."""
        dt = t - self._t
        self._measured = measured
        if not dt >= 0.0:  # first call, after a reset, or time went back
            self._t, self._y, self._u = t, measured, (0.0, 0.0)
            return measured
        k = min(1.0, dt / self.time_constant)
        x = self._y[0] + self._u[0] * dt
        y = self._y[1] + self._u[1] * dt
        x, y = x + k * (measured[0] - x), y + k * (measured[1] - y)
        off = math.hypot(x - measured[0], y - measured[1])
        if off > self.max_offset:
            s = self.max_offset / off
            x, y = measured[0] + s * (x - measured[0]), measured[1] + s * (y - measured[1])
        self._t, self._y = t, (x, y)
        return self._y

    def correction(self) -> Vec:
        """The velocity [m/s] added to the command: (integrated - measured pose at the last
        :meth:`at`) / ``integral_time``, so that the goal the vehicle's position loop holds gets
        the integral of the tracking error; (0, 0) with ``integral_time`` 0 or before :meth:`at`."""
        if self.integral_time == 0.0 or math.isnan(self._t):
            return (0.0, 0.0)
        k = 1.0 / self.integral_time
        return (k * (self._y[0] - self._measured[0]), k * (self._y[1] - self._measured[1]))

    def hold(self, u: Vec) -> None:
        """The law's velocity (8b) [m/s] from now until the next :meth:`at` (without the
        vehicle's lead and gain: what the compensated vehicle flies)."""
        self._u = u

    def reset(self) -> None:
        """Forget the integral: the next :meth:`at` starts again at the measured pose."""
        self._t = math.nan
