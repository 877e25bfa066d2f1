"""The world process's parts: tick statistics and clock following, the records of an emulated
vehicle and of a bearing channel, and the emulated vehicles bound from the config."""

from __future__ import annotations

import select
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from deploy.base import wire
from deploy.base.config import DeployConfig
from deploy.base.linkmodel import DelayLine, LinkCounters, LinkModel
from deploy.base.session import clock_step, initial_positions
from world.mavlink_vehicle import MavlinkVehicle
from world.vehicle import VehicleParams, VehicleState

LINK_FIELDS: Final = tuple(LinkCounters().as_dict())


class Reject(Exception):
    """A request the world answers with ``reply_err``: ``reason`` is the counter name."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail[: wire.STR_MAX]


def reanchor(
    t0: float, offset: float, mono_now: float, wall_now: float
) -> tuple[float, float, float]:
    """Keep the world's mission time (monotonic + ``offset``) on the fleet's wall-clock one
    ``wall_now``: returns (t0, offset, step).  ``t0`` (tick 0 of ``t0 + k dt``) and ``offset``
    move oppositely, so tick k's mission time is unchanged: a step forward is a stall, a step
    back holds the next tick."""
    step = clock_step(offset, mono_now, wall_now)
    return t0 - step, offset + step, step


class TickStats:
    """Loop timing per window: ticks, dynamics steps, lateness [s] past each deadline, skipped
    steps and the wall-clock steps followed (:func:`reanchor`)."""

    def __init__(self, now: float, cpu: float) -> None:
        self.ticks_total = self.catchup = self.skipped = self.overruns = self.clock_steps = 0
        self._late_max_total = self.clock_step_max = 0.0
        self._reset(now, cpu)

    def clock_step(self, step: float) -> None:
        self.clock_steps += 1
        self.clock_step_max = max(self.clock_step_max, abs(step))

    def _reset(self, now: float, cpu: float) -> None:
        self._start, self._cpu0 = now, cpu
        self._ticks = self._steps = 0
        self._late_sum = self._late_max = 0.0

    def record(self, lateness: float, steps: int, skipped: int, dt: float) -> None:
        self._ticks += 1
        self._steps += steps
        self.ticks_total += 1
        self._late_sum += lateness
        self._late_max = max(self._late_max, lateness)
        self._late_max_total = max(self._late_max_total, lateness)
        self.catchup += steps - 1
        self.skipped += skipped
        self.overruns += lateness >= dt

    def snapshot(self, now: float, cpu: float) -> dict[str, wire.MetricValue]:
        """The window's figures (rate [Hz], lateness [ms], CPU [% of one core]); resets it."""
        span = max(now - self._start, 1e-9)
        out: dict[str, wire.MetricValue] = {
            "tick.rate_hz": round(self._ticks / span, 2),
            "tick.step_rate_hz": round(self._steps / span, 2),
            "tick.late_mean_ms": round(1e3 * self._late_sum / max(self._ticks, 1), 3),
            "tick.late_max_ms": round(1e3 * self._late_max, 3),
            "tick.late_max_total_ms": round(1e3 * self._late_max_total, 3),
            "tick.ticks": self.ticks_total,
            "tick.catchup_steps": self.catchup,
            "tick.skipped_steps": self.skipped,
            "tick.overruns": self.overruns,
            "clock.steps": self.clock_steps,
            "clock.step_max_ms": round(1e3 * self.clock_step_max, 3),
            "cpu_pct": round(100.0 * (cpu - self._cpu0) / span, 1),
        }
        self._reset(now, cpu)
        return out


@dataclass(eq=False, slots=True)
class Emulated:
    """One emulated vehicle with its pose publisher, mocap delay line and counters."""

    agent: int
    vehicle: MavlinkVehicle
    line: DelayLine[bytes]
    publisher: Any = None
    captured: int = 0
    dropped: int = 0
    published: int = 0
    thinned: int = 0
    next_seq: int = 0  # the first frame that goes out (rates.agent_pose_hz: every k-th)


class Pending:
    """A bearing reply waiting in the link: the held query and how many copies are still due."""

    __slots__ = ("copies", "key", "payload", "query")

    def __init__(self, query: Any, key: str, payload: bytes) -> None:
        self.query, self.key, self.payload = query, key, payload
        self.copies = 0

    def release(self) -> None:
        """One copy is done with; the last one finalizes the held query."""
        self.copies -= 1
        if self.copies == 0:
            self.query.drop()


@dataclass(eq=False, slots=True)
class BearingChannel:
    """Agent i's bearing sensor generator and reply link."""

    rng: np.random.Generator
    line: DelayLine[Pending]
    lost: int = 0
    replies: int = 0


def vehicle_params(cfg: DeployConfig) -> VehicleParams:
    v = cfg.vehicles
    return VehicleParams(model=v.model, tau_v=v.tau_v_s, a_max=v.a_max, v_max=v.v_max)


def bind_vehicles(cfg: DeployConfig) -> list[Emulated]:
    """Bind every emulated vehicle's UDP port; on failure close those bound and raise OSError."""
    real = {r.agent for r in cfg.vehicles.real}
    params = vehicle_params(cfg)
    z = cfg.vehicles.altitude_m
    out: list[Emulated] = []
    try:
        for i, (x, y) in enumerate(initial_positions(cfg), start=1):
            if i in real:
                continue
            port = cfg.vehicles.port(i)
            try:
                start = (float(x), float(y), float(z))  # initial_positions may give numpy floats
                vehicle = MavlinkVehicle(i, port, params, VehicleState(start))
            except OSError as exc:
                raise OSError(f"vehicle {i}: cannot bind UDP 127.0.0.1:{port}: {exc}") from exc
            line: DelayLine[bytes] = DelayLine(
                LinkModel(cfg.links.mocap.model(), cfg.links.rng("mocap", i))
            )
            out.append(Emulated(i, vehicle, line))
    except BaseException:
        for em in out:
            em.vehicle.close()
        raise
    return out


def link_totals(counters: list[LinkCounters]) -> dict[str, float]:
    total = dict.fromkeys(LINK_FIELDS, 0)
    for c in counters:
        for name, value in c.as_dict().items():
            total[name] += value
    total["total_delay_s"] = round(float(total["total_delay_s"]), 6)
    return total


class VehicleSockets:
    """The emulated vehicles' sockets, read at the ticks (mission time ``t`` of the tick about
    to step), so the loop wakes at its ticks, not for every setpoint of the fleet."""

    def __init__(self, vehicles: list[Any]) -> None:
        self._poll = select.poll()
        self._by_fd: dict[int, Any] = {}
        for v in vehicles:
            self._by_fd[v.fileno()] = v
            self._poll.register(v.fileno(), select.POLLIN)

    def read(self, t: float) -> None:
        if self._by_fd:
            for fd, _ in self._poll.poll(0):
                self._by_fd[fd].poll(t)
