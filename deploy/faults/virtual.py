"""A virtual-clock fleet: the scenarios that need only link models, flown in one process on one
``(time, sequence)`` event heap (docs/FAULTS.md, "Two ways to fly a scenario"; of the MAVLink
telemetry, LOCAL_POSITION_NED is modelled); its :class:`deploy.faults.runner.RunRecord` has
``extras["virtual"]`` True."""

from __future__ import annotations

import heapq
import itertools
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agent.clock_sync import ClockSample, estimate
from agent.core.row import CloudRow
from agent.process import new_shell
from cloud.table import Reject, RowTable
from deploy.base import wire
from deploy.base.config import DeployConfig, dump_config, initial_positions, parse_config
from deploy.base.linkmodel import LinkModel, summed
from deploy.faults.runner import RunRecord, Seen, write_csv
from deploy.faults.settings import MISSION_S
from deploy.launch.observer import Observer
from radio.commander import Commander, CommanderMode
from radio.mavlink_codec import DatagramParser, Encoder
from radio.startup import KeepAlive, keepalive_action
from radio.watchdog import Action, CommandWatchdog, Stream
from world import offboard, vehicle
from world.bearing_sensor import bearing_rng, measure
from world.mavlink_vehicle import decode_setpoint
from world.mocap import MocapParams, capture, mocap_rng
from world.parts import vehicle_params, vehicle_wind
from world.wind import Wind

HOP_S = 0.0005  # one hop between two processes [s] (a Zenoh put on loopback), on every link
START_S = -0.5  # the fleet runs from this mission time [s]: the agents hover until t = 0
MIN_WAKE_S = 1e-4  # shortest interval between two wake-ups of one agent [s] (never spins)
LOCAL_POSITION_HZ = 50.0  # the world's LOCAL_POSITION_NED rate [Hz] (world.px4_telemetry)
_CALM = (0.0, 0.0, 0.0)


class EventHeap:
    """Events ``fn(*args)`` at virtual times, in ``(time, sequence)`` order (SimPy style)."""

    def __init__(self, now: float) -> None:
        self.now = now
        self._heap: list[tuple[float, int, Callable[..., None], tuple[Any, ...]]] = []
        self._seq = itertools.count()

    def at(self, t: float, fn: Callable[..., None], *args: Any) -> None:
        heapq.heappush(self._heap, (max(t, self.now), next(self._seq), fn, args))

    def hop(self, fn: Callable[..., None], *args: Any) -> None:
        """``fn(*args)`` one hop (:data:`HOP_S`) from now."""
        self.at(self.now + HOP_S, fn, *args)

    def run_until(self, t_end: float) -> None:
        heap = self._heap
        while heap and heap[0][0] <= t_end:
            self.now, _, fn, args = heapq.heappop(heap)
            fn(*args)
        self.now = t_end


def links(cfg: DeployConfig, name: str, *stream: int) -> LinkModel:
    """One instance of link ``name``, seeded as the process that owns it seeds it."""
    return LinkModel(getattr(cfg.links, name).model(), cfg.links.rng(name, *stream))


class Agent:
    """One agent process: its shell, its clock (``offset`` [s] ahead of the world's) and its
    next wake-up; every input is followed by a tick, as in the process's loop."""

    def __init__(self, fleet: VirtualFleet, i: int, offset: float, cfg: DeployConfig) -> None:
        self.fleet, self.i, self.offset = fleet, i, offset
        self.shell = new_shell(cfg, i, Transport(fleet, i))
        self.wake_at = math.inf
        self.clock: dict[str, Any] = {"synced": False, "offset_s": 0.0}

    def local(self, t: float) -> float:
        return t + self.offset

    def sync(self, samples: int, max_rtt: float, t0: float) -> None:
        """Round trips to the world's clock before the mission; the offset of the fastest."""
        sent = [t0 + k * 0.01 for k in range(samples)]
        trips = [ClockSample(self.local(t), t + HOP_S, self.local(t + 2 * HOP_S)) for t in sent]
        est = estimate(trips, max_rtt)
        if est is not None:
            self.offset += est.offset
            self.clock = {"synced": True, "offset_s": est.offset}
            self.clock.update(error_bound_s=est.error_bound, samples=est.samples)

    def pose(self, pose: wire.Pose) -> None:
        now = self.local(self.fleet.heap.now)
        if self.shell.takes_pose(pose):
            self.fleet.seen.taken.setdefault(self.i, []).append(pose.t)
        self.shell.on_pose(now, pose)
        self.tick()

    def reply(self, req_id: int, msg: Any) -> None:
        self.shell.on_reply(self.local(self.fleet.heap.now), req_id, msg)
        self.tick()

    def wake(self, at: float) -> None:
        if at == self.wake_at:
            self.wake_at = math.inf
            self.tick()

    def tick(self) -> None:
        t = self.fleet.heap.now
        now = self.local(t)
        self.shell.tick(now)
        nxt = max(self.shell.next_wakeup(now) - self.offset, t + MIN_WAKE_S)
        if nxt < self.wake_at:
            self.wake_at = nxt
            self.fleet.heap.at(nxt, self.wake, nxt)


class Transport:
    """:class:`agent.shell.Transport` of agent ``i`` onto the fleet's heap: each message
    arrives one hop later at the part that serves it."""

    def __init__(self, fleet: VirtualFleet, i: int) -> None:
        self.fleet, self.i, self.hop = fleet, i, fleet.heap.hop

    def request_bearing(self, req_id: int, msg: wire.BearingRequest) -> None:
        self.hop(self.fleet.world.bearing, self.i, req_id)

    def request_row(self, req_id: int, agent: int) -> None:
        self.hop(self.fleet.cloud.read, self.i, req_id, agent)

    def write_row(self, req_id: int, row: CloudRow) -> None:
        self.hop(self.fleet.cloud.write, self.i, req_id, row)

    def publish_command(self, cmd: wire.VelocityCommand) -> None:
        self.hop(self.fleet.radio.command, cmd)

    def publish_telemetry(self, msg: wire.AgentTelemetry) -> None:
        self.hop(self.fleet.on_telemetry, msg)

    def publish_event(self, msg: wire.AgentEvent) -> None:
        self.hop(self.fleet.on_event, msg)


class Cloud:
    """The cloud process: Table I, answering each request one hop later."""

    def __init__(self, fleet: VirtualFleet) -> None:
        self.fleet = fleet
        self.table = RowTable(fleet.n)

    def read(self, i: int, req_id: int, agent: int) -> None:
        answer = self.table.get(agent) or wire.NoRow(agent)
        self.fleet.heap.hop(self.fleet.agents[i].reply, req_id, answer)

    def write(self, i: int, req_id: int, row: CloudRow) -> None:
        verdict = self.table.apply(row)
        if isinstance(verdict, Reject):
            ack = wire.WriteAck(i, row.tau, False, verdict.reason)
        else:
            ack = wire.WriteAck(i, row.tau, True, "stored" if verdict.changed else "duplicate")
        self.fleet.heap.hop(self.fleet.agents[i].reply, req_id, ack)


@dataclass(slots=True)
class Craft:
    """One emulated vehicle: its state, its offboard watchdog and the hold or landing setpoint
    latched for the watchdog's episode (the world's :func:`world.offboard.vehicle_setpoint`)."""

    agent: int
    state: vehicle.VehicleState
    offboard: offboard.OffboardState
    params: vehicle.VehicleParams
    wind: Wind | None = None
    latch: offboard.Latch | None = None

    def watch(self, t: float) -> None:
        """The vehicle's own failsafe: hold, then land, without setpoints."""
        if t >= offboard.tick_due(self.offboard):
            self.offboard, _ = offboard.handle(self.offboard, offboard.Tick(t))

    def step(self, dt: float) -> None:
        """The dynamics over ``dt`` [s], in the vehicle's wind."""
        guided = offboard.guidance(self.offboard)
        sp, self.latch = offboard.vehicle_setpoint(guided, self.state, self.latch)
        wind = self.wind.step(dt) if self.wind is not None else _CALM
        self.state = vehicle.step(self.state, sp, dt, self.params, wind)


class World:
    """The world process: vehicles stepped at ``world_hz``, mocap frames at ``mocap_hz``
    through ``links.mocap``, the bearing sensor answering through ``links.bearing``,
    LOCAL_POSITION_NED at :data:`LOCAL_POSITION_HZ` to the radio's Commanders."""

    def __init__(self, fleet: VirtualFleet) -> None:
        cfg = fleet.cfg
        self.fleet = fleet
        self.dt = 1.0 / cfg.rates.world_hz
        self.every = max(1, round(cfg.rates.world_hz / cfg.rates.mocap_hz))
        self.every_local = max(1, round(cfg.rates.world_hz / LOCAL_POSITION_HZ))
        s = cfg.sensors
        self.mocap = MocapParams(s.mocap_noise_std_m, s.mocap_dropout_p, s.mocap_latency_s)
        self.mocap_rng = mocap_rng(cfg.initial.seed)
        self.target = (cfg.target.x, cfg.target.y)
        ready = offboard.OffboardState(
            offboard.Phase.OFFBOARD,
            offboard.FlightMode.OFFBOARD,
            last_setpoint=vehicle.VelocitySetpoint((0.0, 0.0, 0.0)),
            last_setpoint_t=START_S,
        )
        self.crafts: dict[int, Craft] = {}
        for i, (x, y) in enumerate(initial_positions(cfg), start=1):
            state = vehicle.VehicleState((x, y, cfg.vehicles.altitude_m))
            self.crafts[i] = Craft(i, state, ready, vehicle_params(cfg, i), vehicle_wind(cfg, i))
        self.parser = DatagramParser()
        self.mocap_links = {i: links(cfg, "mocap", i) for i in self.crafts}
        self.bearing_links = {i: links(cfg, "bearing", i) for i in self.crafts}
        self.bearing_rngs = {i: bearing_rng(cfg.initial.seed, i) for i in self.crafts}
        self.k = self.frame = 0  # world ticks, mocap frames
        self.counts = dict.fromkeys(
            ("mocap.frames", "mocap.dropped", "bearing.replies", "bearing.lost"), 0
        )

    def tick(self) -> None:
        t = self.fleet.heap.now
        for c in self.crafts.values():
            c.watch(t)
        self.fleet.radio.tick(t)
        if self.k % self.every == 0:
            self._capture(t)
        if self.k % self.every_local == 0:
            for c in self.crafts.values():
                self.fleet.radio.telemetry(c.agent, c.state.position)
        for c in self.crafts.values():
            c.step(self.dt)
        self.k += 1
        self.fleet.heap.at(START_S + self.k * self.dt, self.tick)

    def _capture(self, t: float) -> None:
        truth = np.array([c.state.position for c in self.crafts.values()])
        frame = capture(t, truth, self.mocap, self.mocap_rng)
        self.counts["mocap.frames"] += 1
        heap, fleet = self.fleet.heap, self.fleet
        for j, (i, kept) in enumerate(zip(self.crafts, frame.kept.tolist(), strict=True)):
            if not kept:
                self.counts["mocap.dropped"] += 1
                continue
            x, y, z = frame.positions[j].tolist()
            pose = wire.Pose(i, t, x, y, z, self.frame)
            for d in self.mocap_links[i].transmit(frame.t_release):
                heap.at(d + HOP_S, fleet.deliver_pose, pose)
        self.frame += 1

    def setpoint(self, i: int, v: tuple[float, float, float]) -> None:
        self._received(i, vehicle.VelocitySetpoint(v))

    def setpoint_frame(self, i: int, frame: bytes) -> None:
        """A SET_POSITION_TARGET_LOCAL_NED frame, decoded as the world's vehicles decode it."""
        messages, _, _ = self.parser.parse(frame)
        for msg in messages:
            sp = decode_setpoint(msg)
            if sp is not None:
                self._received(i, sp)

    def _received(self, i: int, sp: offboard.OffboardSetpoint) -> None:
        c = self.crafts[i]
        event = offboard.SetpointReceived(self.fleet.heap.now, sp)
        c.offboard, _ = offboard.handle(c.offboard, event)

    def bearing(self, i: int, req_id: int) -> None:
        """A bearing query: measured now from the vehicle's true position (eq. (6))."""
        t = self.fleet.heap.now
        x, y, _ = self.crafts[i].state.position
        phi = measure(
            self.target, (x, y), self.fleet.cfg.sensors.bearing_noise_std_rad, self.bearing_rngs[i]
        )
        msg = wire.Bearing(i, t, phi[0], phi[1])
        times = self.bearing_links[i].transmit(t)
        self.counts["bearing.replies" if times else "bearing.lost"] += 1
        for d in times:
            self.fleet.heap.at(d + HOP_S, self.fleet.agents[i].reply, req_id, msg)


class Radio:
    """The radio bridge: ``links.command`` in, the command watchdog, setpoints re-streamed at
    ``setpoint_rate_hz`` while fresh, out through ``links.mavlink``, LOCAL_POSITION_NED back
    through its other leg.  A vehicle in velocity mode gets the velocity itself; in another
    mode (``DeployConfig.setpoint_mode``) the radio's :class:`Commander` makes the MAVLink
    frames, on the radio's clock."""

    def __init__(self, fleet: VirtualFleet) -> None:
        cfg = fleet.cfg
        self.fleet = fleet
        agents = range(1, fleet.n + 1)
        self.period = {i: 1.0 / r.setpoint_rate_hz for r in cfg.radios for i in r.agents}
        self.watchdogs = {i: CommandWatchdog() for i in agents}
        self.velocity = {i: (0.0, 0.0, 0.0) for i in agents}
        self.last_sent = dict.fromkeys(agents, -math.inf)
        self.command_links = {i: links(cfg, "command", i) for i in agents}
        self.mavlink_links = {i: links(cfg, "mavlink", i, 0) for i in agents}
        self.telemetry_links = {i: links(cfg, "mavlink", i, 1) for i in agents}
        self.commanders: dict[int, Commander] = {}
        for i in agents:
            mode = cfg.setpoint_mode(i)
            if mode != "velocity":
                self.commanders[i] = self._commander(i, mode)  # type: ignore[arg-type]

    def _commander(self, i: int, mode: CommanderMode) -> Commander:
        def send(frame: bytes) -> None:
            self.last_sent[i] = self.fleet.heap.now
            for d in self.mavlink_links[i].transmit(self.fleet.heap.now):
                self.fleet.heap.at(d + HOP_S, self.fleet.world.setpoint_frame, i, frame)

        encoder = Encoder(target_system=i, source_system=255)
        return Commander(send, encoder=encoder, mode=mode, clock=lambda: self.fleet.heap.now)

    def command(self, cmd: wire.VelocityCommand) -> None:
        for d in self.command_links[cmd.agent].transmit(self.fleet.heap.now):
            self.fleet.heap.at(d, self.arrived, cmd)

    def arrived(self, cmd: wire.VelocityCommand) -> None:
        t = self.fleet.heap.now
        if self.watchdogs[cmd.agent].on_command(cmd.seq, t) is Action.SEND:
            c = self.commanders.get(cmd.agent)
            if c is not None:
                c.send_velocity_world_setpoint(cmd.vx, cmd.vy, cmd.vz, 0.0)
                return
            self.velocity[cmd.agent] = (cmd.vx, cmd.vy, cmd.vz)
            self._send(cmd.agent, t)

    def telemetry(self, i: int, position: tuple[float, float, float]) -> None:
        """The vehicle's LOCAL_POSITION_NED, sent now; it anchors a Commander's goal."""
        c = self.commanders.get(i)
        if c is None:
            return
        for d in self.telemetry_links[i].transmit(self.fleet.heap.now):
            self.fleet.heap.at(d + HOP_S, c.observe_position, position)

    def tick(self, t: float) -> None:
        for i, dog in self.watchdogs.items():
            act = dog.tick(t)
            c = self.commanders.get(i)
            if act is Action.HOLD:
                self.velocity[i] = (0.0, 0.0, 0.0)
                if c is not None:
                    c.send_stop_setpoint()
                else:
                    self._send(i, t)
                continue
            stopped, integrating = dog.state is Stream.STOPPED, c is not None and c.integrating
            keep = keepalive_action(
                t, self.last_sent[i], self.period[i], stopped=stopped, integrating=integrating
            )
            if keep is KeepAlive.ADVANCE and c is not None:
                c.advance(t - self.last_sent[i])
            elif keep is KeepAlive.RESEND:
                if c is None:
                    self._send(i, t)
                else:
                    c.resend()

    def _send(self, i: int, t: float) -> None:
        self.last_sent[i] = t
        v = self.velocity[i]
        for d in self.mavlink_links[i].transmit(t):
            self.fleet.heap.at(d + HOP_S, self.fleet.world.setpoint, i, v)


class VirtualFleet:
    """The whole fleet on one event heap (module docstring)."""

    def __init__(
        self,
        cfg: DeployConfig,
        offsets: Mapping[int, float] | None = None,
        agent_sets: Mapping[int, Mapping[str, str]] | None = None,
    ) -> None:
        self.cfg, self.n = cfg, cfg.fleet.n
        self.heap = EventHeap(START_S)
        self.observer = Observer(self.n, (cfg.target.x, cfg.target.y), cfg.fleet.d_star)
        self.seen = Seen()
        self.cloud = Cloud(self)
        self.world = World(self)
        self.radio = Radio(self)
        sets, offs = agent_sets or {}, offsets or {}
        self.agents: dict[int, Agent] = {}
        for i in range(1, self.n + 1):  # an agent's config: the process's, with its --set
            own = parse_config(dump_config(cfg), dict(sets[i])) if sets.get(i) else cfg
            self.agents[i] = Agent(self, i, offs.get(i, 0.0), own)
        for a in self.agents.values():
            if cfg.clock.sync:
                a.sync(cfg.clock.samples, cfg.clock.max_rtt_s, START_S - 1.0)
            self.heap.at(START_S, a.tick)
        self.heap.at(START_S, self.world.tick)

    def deliver_pose(self, pose: wire.Pose) -> None:
        self.observer.on_pose(pose)
        self.agents[pose.agent].pose(pose)

    def on_event(self, e: wire.AgentEvent) -> None:
        self.observer.on_event(e)
        self.seen.on_event(e)

    def on_telemetry(self, msg: wire.AgentTelemetry) -> None:
        self.seen.telemetry.append((msg, self.heap.now))

    def run(self, until: float) -> None:
        self.heap.run_until(until)

    def metrics(self) -> dict[str, Any]:
        """Every process's metrics, in the shape the processes write them."""
        out: dict[str, Any] = {
            f"agent-{i}": {**a.shell.metrics(), "clock": dict(a.clock)}
            for i, a in self.agents.items()
        }
        w = self.world
        main: dict[str, Any] = dict(w.counts)
        for name, models in (("mocap", w.mocap_links), ("bearing", w.bearing_links)):
            c = summed(m.counters for m in models.values())
            main[f"link.{name}.sent"] = c.sent
            main[f"link.{name}.dropped_partition"] = c.dropped_partition
            main[f"link.{name}.dropped"] = c.dropped
        keys = ("watchdog_holds", "watchdog_lands", "setpoints")
        vehicles = {
            str(i): {k: getattr(c.offboard.counters, k) for k in keys} for i, c in w.crafts.items()
        }
        out["world"] = {"main": main, "vehicles": vehicles}
        legs = {"mavlink_out": self.radio.mavlink_links, "command": self.radio.command_links}
        for radio in self.cfg.radios:
            values: dict[str, Any] = {}
            for leg, models in legs.items():
                c = summed(models[i].counters for i in radio.agents)
                values[f"linkmodel.{leg}.sent"] = c.sent
                values[f"linkmodel.{leg}.dropped"] = c.dropped
            out[f"radio-{radio.name}"] = {"values": values}
        return out


def run_virtual(
    name: str,
    cfg: DeployConfig,
    out: Path,
    *,
    mission_s: float = MISSION_S,
    offsets: Mapping[int, float] | None = None,
    agent_sets: Mapping[int, Mapping[str, str]] | None = None,
) -> RunRecord:
    """Fly ``cfg`` on the virtual clock to mission time ``mission_s`` [s]; ``offsets``: each
    agent's clock ahead of the world's [s] (``--clock-offset``); ``agent_sets``: an agent's own
    config overrides (its process's ``--set KEY=VALUE``).  The record's ``offsets`` are what
    synchronisation left of them."""
    start, cpu = time.monotonic(), time.process_time()
    fleet = VirtualFleet(cfg, offsets, agent_sets)
    fleet.run(mission_s)
    run_dir = out / name
    run_dir.mkdir(parents=True, exist_ok=True)
    # each agent's clock against the world's as it ran (after its synchronisation, if any)
    offs = {i: a.offset for i, a in fleet.agents.items() if a.offset != 0.0}
    rec = RunRecord(name, cfg, run_dir, fleet.observer, fleet.seen, offs, {"stop": mission_s})
    rec.processes, rec.rows = fleet.metrics(), fleet.cloud.table.rows()
    rec.extras.update(virtual=True, stall=None, fleet=fleet)
    for i in range(1, fleet.n + 1):
        rec.ends[i] = [(mission_s + offs.get(i, 0.0), math.inf)]
    write_csv(rec)
    rec.wall_s = time.monotonic() - start
    rec.extras["cpu_s"] = time.process_time() - cpu
    return rec
