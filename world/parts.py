"""The world process's parts (:mod:`world.process`): its loop's tick statistics and clock
following, the records of an emulated vehicle and of a bearing channel, the emulated vehicles
bound from the config and their sockets, read at the ticks."""

from __future__ import annotations

import select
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
    """Keep the world's mission time (monotonic + ``offset``) on the fleet's wall-clock mission
    time ``wall_now``: returns (t0, offset, step).  ``t0`` is the monotonic instant of tick 0
    of the schedule ``t0 + k dt``; both move by the opposite of each other, so the mission
    time of tick k (``t0 + offset + k dt``) is unchanged and the schedule absorbs the step.
    A step forward makes the ticks of the gap due at once (the loop's catch-up, and past
    ``MAX_CATCHUP_S`` its skip, like any stall); a step back makes the next tick wait for the
    wall clock to come back: the vehicles hold.  No step within ``session.CLOCK_STEP_S``."""
    step = clock_step(offset, mono_now, wall_now)
    return t0 - step, offset + step, step


class TickStats:
    """Loop timing per window: tick handler runs and dynamics steps (a late tick makes up
    with extra steps), lateness [s] of each tick's start past its deadline, skipped steps,
    and the steps of the wall clock the world followed (:func:`reanchor`)."""

    __slots__ = ("_cpu0", "_late_max", "_late_max_total", "_late_sum", "_start", "_steps",
                 "_ticks", "catchup", "clock_step_max", "clock_steps", "overruns", "skipped",
                 "ticks_total")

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


class Emulated:
    """One emulated vehicle with its pose publisher, mocap delay line and counters."""

    __slots__ = (
        "agent", "captured", "dropped", "line", "next_seq", "published", "publisher", "thinned",
        "vehicle",
    )

    def __init__(self, agent: int, vehicle: MavlinkVehicle, line: DelayLine[bytes]) -> None:
        self.agent = agent
        self.vehicle = vehicle
        self.line = line
        self.publisher: Any = None
        self.captured = self.dropped = self.published = self.thinned = 0
        self.next_seq = 0  # the first frame that goes out (rates.agent_pose_hz: every k-th)


class Pending:
    """A bearing reply waiting in the link: the held query and how many copies are still due."""

    __slots__ = ("copies", "key", "payload", "query")

    def __init__(self, query: Any, key: str, payload: bytes) -> None:
        self.query, self.key, self.payload = query, key, payload
        self.copies = 0


class BearingChannel:
    """Agent i's bearing sensor generator and reply link."""

    __slots__ = ("line", "lost", "replies", "rng")

    def __init__(self, rng: np.random.Generator, line: DelayLine[Pending]) -> None:
        self.rng, self.line = rng, line
        self.lost = self.replies = 0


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
    """The emulated vehicles' sockets, read at the ticks: :meth:`read` hands every datagram
    waiting to its vehicle at the mission time ``t`` of the tick about to step the dynamics.
    A setpoint takes effect at the first step after its arrival, as when each was read at
    once, but the loop wakes at its ticks only, not for every setpoint of the fleet."""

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
