"""The vehicle models' tables of the configuration: ``[vehicles.multicopter]`` and
``[vehicles.wind]`` (read by :mod:`deploy.base.config`'s ``VehiclesSection``), and the check
that a real vehicle's start keeps its distance from the other agents' starts.

The multicopter's defaults are PX4's (:mod:`world.multicopter` cites each parameter); the
wind is :mod:`world.wind`'s (steady plus first-order Gauss-Markov gusts, seeded per agent).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from deploy.base.typed_config import Issue, between, ge, gt, lt, setting


@dataclass(frozen=True, slots=True)
class MulticopterSection:
    """The "multicopter" model's velocity loop: time constants [s], integral gains [1/s^2],
    acceleration [m/s^2] and jerk [m/s^3] limits, speed limits [m/s], tilt limit [deg],
    linear rotor drag [1/s], and its horizontal position-loop gain [1/s]; PX4's defaults."""

    tau_xy_s: float = setting(1.0 / 1.8, check=(gt(0),))
    tau_z_s: float = setting(0.25, check=(gt(0),))
    ki_xy: float = setting(0.4, check=(ge(0),))
    ki_z: float = setting(2.0, check=(ge(0),))
    acc_hor: float = setting(3.0, check=(gt(0),))
    acc_up: float = setting(4.0, check=(gt(0),))
    acc_down: float = setting(3.0, check=(gt(0),))
    jerk: float = setting(4.0, check=(gt(0),))
    v_max_xy: float = setting(12.0, check=(gt(0),))
    v_max_up: float = setting(3.0, check=(gt(0),))
    v_max_down: float = setting(1.5, check=(gt(0),))
    tilt_max_deg: float = setting(45.0, check=(gt(0), lt(90)))
    drag: float = setting(0.15, check=(ge(0),))
    kp_xy: float = setting(0.95, check=(gt(0),))


@dataclass(frozen=True, slots=True)
class WindSection:
    """Wind on the multicopters: steady ``speed_m_s`` toward ``direction_deg`` (counter-
    clockwise from east, world frame), gusts of ``gust_std_m_s`` per horizontal component
    with correlation time ``gust_tau_s``; agent i's gusts are seeded by ``[seed, i]``."""

    speed_m_s: float = setting(0.0, check=(ge(0),))
    direction_deg: float = setting(0.0, check=(between(-360, 360),))
    gust_std_m_s: float = setting(0.0, check=(ge(0),))
    gust_tau_s: float = setting(2.0, check=(gt(0),))
    seed: int = 0


def start_issues(cfg: Any, n: int) -> Iterator[Issue]:
    """A real vehicle's start closer than ``vehicles.start_separation_m`` [m] to another
    agent's start, for a ``DeployConfig`` ``cfg`` of ``n`` agents.  A real vehicle's start is
    its ``start``, else its entry of ``initial.positions``, else unknown (not checked); the
    others' are those of ``InitialSection.starts``."""
    pos, known = cfg.initial.positions, []
    if pos is not None and len(pos) != n:
        return  # DeployConfig._issues reports the positions first
    for k, r in enumerate(cfg.vehicles.real):
        if not 1 <= r.agent <= n:
            continue
        if r.start is not None:
            known.append((f"vehicles.real[{k}].start", r.agent, r.start))
        elif pos is not None:
            known.append((f"initial.positions[{r.agent - 1}]", r.agent, pos[r.agent - 1]))
    if not known:
        return
    starts = list(cfg.initial.starts(n, (cfg.target.x, cfg.target.y)))
    for _, agent, start in known:
        starts[agent - 1] = start
    separation = cfg.vehicles.start_separation_m
    for key, agent, start in known:
        for j, other in enumerate(starts, start=1):
            d = math.dist(start, other)
            if j != agent and d < separation:
                yield Issue(
                    key,
                    [float(start[0]), float(start[1])],
                    f"a start at least vehicles.start_separation_m = {separation} m from "
                    f"agent {j}'s start [{other[0]:.3f}, {other[1]:.3f}] (it is {d:.3f} m away)",
                )
