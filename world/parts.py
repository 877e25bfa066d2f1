"""The world process's parts: tick statistics and clock following, the records of an emulated
vehicle and of a bearing channel, the emulated vehicles bound from the config, and the snapshot
of their states a restarted world resumes from."""

from __future__ import annotations

import json
import math
import select
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from deploy.base import wire
from deploy.base.config import DeployConfig, initial_positions
from deploy.base.linkmodel import DelayLine, LinkModel
from deploy.base.session import clock_step, write_json
from world.mavlink_vehicle import MavlinkVehicle
from world.multicopter import MulticopterParams
from world.vehicle import VehicleParams, VehicleState
from world.wind import Wind, WindParams


class Reject(Exception):
    """A request the world answers with ``reply_err``: ``reason`` is the counter name."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason, self.detail = reason, detail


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


@dataclass(eq=False, slots=True)
class Pending:
    """A bearing reply waiting in the link: the held query and how many copies are still due."""

    query: Any
    key: str
    payload: bytes
    copies: int = 0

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


def vehicle_params(cfg: DeployConfig, agent: int | None = None) -> VehicleParams:
    """The dynamics of ``agent``'s emulated vehicle (``vehicles.models``; None: the fleet's)."""
    v = cfg.vehicles
    model = v.model if agent is None else v.model_of(agent)
    # the config names the parameters, its time constants with their unit (tau_xy_s)
    multicopter = MulticopterParams(
        **{key.removesuffix("_s"): value for key, value in asdict(v.multicopter).items()}
    )
    return VehicleParams(
        model=model, tau_v=v.tau_v_s, a_max=v.a_max, v_max=v.v_max, multicopter=multicopter
    )


def vehicle_wind(cfg: DeployConfig, agent: int) -> Wind | None:
    """``agent``'s wind (``vehicles.wind``, gusts seeded by ``[seed, agent]``), None if calm
    or if its vehicle is not a multicopter (the only model that feels it)."""
    w = cfg.vehicles.wind
    params = WindParams(
        w.speed_m_s, math.radians(w.direction_deg), w.gust_std_m_s, w.gust_tau_s, w.seed
    )
    if not params.enabled or cfg.vehicles.model_of(agent) != "multicopter":
        return None
    return Wind.seeded(params, agent)


def bind_vehicles(
    cfg: DeployConfig, resume: Mapping[int, VehicleState] | None = None
) -> list[Emulated]:
    """Bind every emulated vehicle's UDP port, each at its start or its state in ``resume``;
    on failure close those bound and raise OSError."""
    real = {r.agent for r in cfg.vehicles.real}
    z = cfg.vehicles.altitude_m
    out: list[Emulated] = []
    try:
        for i, (x, y) in enumerate(initial_positions(cfg), start=1):
            if i in real:
                continue
            port = cfg.vehicles.port(i)
            try:
                start = (float(x), float(y), float(z))  # initial_positions may give numpy floats
                state = (resume or {}).get(i) or VehicleState(start)
                params, wind = vehicle_params(cfg, i), vehicle_wind(cfg, i)
                vehicle = MavlinkVehicle(i, port, params, state, wind=wind)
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


SNAPSHOT_FILE: Final = "world_state.json"
"""In the run folder: the emulated vehicles' states, rewritten whole 20 times a second (a
restarted world resumes them at most 50 ms back)."""
SNAPSHOT_HZ: Final = 20.0


@dataclass(frozen=True, slots=True)
class Snapshot:
    """The vehicles' states [m, m/s; world ENU] at mission time ``t`` [s] and the mocap frame
    ``seq`` taken last, as a world of the same run (``epoch``) wrote them."""

    t: float
    seq: int
    states: dict[int, VehicleState]

    def first_seq(self, t_now: float, mocap_hz: float) -> int:
        """A frame number above every one the writer can have sent by ``t_now`` [s] (frames
        come at ``mocap_hz``): agents drop a pose whose number is not above the last."""
        return self.seq + 2 + math.ceil(max(0.0, t_now - self.t) * mocap_hz)


def write_snapshot(path: Path, epoch: float, t: float, seq: int, emulated: list[Emulated]) -> None:
    """The states of ``emulated`` at mission time ``t`` [s], atomically (a reader never sees
    half a file)."""
    vehicles = {
        str(em.agent): [list(em.vehicle.state.position), list(em.vehicle.state.velocity)]
        for em in emulated
    }
    write_json(path, {"epoch": epoch, "t": t, "seq": seq, "vehicles": vehicles})


def read_snapshot(path: Path, epoch: float) -> Snapshot | None:
    """The snapshot at ``path`` if a world of this run (the same ``epoch``) wrote it, else None
    (no file, another run's, unreadable): a restarted world resumes from it, so the vehicles do
    not jump back to their starts (a real vehicle does not move because mocap restarted)."""
    try:
        data = json.loads(path.read_text())
        if data["epoch"] != epoch:
            return None
        states = {
            int(a): VehicleState(tuple(map(float, p)), tuple(map(float, v)))  # type: ignore[arg-type]
            for a, (p, v) in data["vehicles"].items()
        }
        return Snapshot(float(data["t"]), int(data["seq"]), states)
    except (OSError, ValueError, KeyError, TypeError):
        return None
