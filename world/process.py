"""The ``world`` process: the physical world and the lab around it, over Zenoh (thin shell).

One emulated :class:`~world.mavlink_vehicle.MavlinkVehicle` per agent not in ``vehicles.real``,
the mocap (``Pose.seq`` is the frame number, so receivers see drops as gaps; with
``rates.agent_pose_hz`` only the frames the router's throttle passes are sent), the fleet's
clock and the bearing sensor (eq. (6); real vehicles are measured from their latest pose).
One loop ticks at ``rates.world_hz``: tick k's mission time is ``T0 + k dt``, the stamp of the
state it describes; the schedule follows wall-clock steps (:func:`world.parts.reanchor`), a late
loop catches up to ``MAX_CATCHUP_S``, a longer stall is skipped.  Zenoh callbacks only enqueue;
delayed replies go out on the first tick at or after their due time.  A world restarted in the
same run resumes from the snapshot (``parts.SNAPSHOT_FILE``), its frame numbers above the last."""

from __future__ import annotations

import contextlib
import gc
import math
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import zenoh

from deploy.base import realtime, wire
from deploy.base.config import DeployConfig
from deploy.base.inbox import Inbox
from deploy.base.linkmodel import DelayLine, LinkModel
from deploy.base.plausibility import Refusals, pose_refusal
from deploy.base.qos import declare_publisher
from deploy.base.recording import Recording, circle
from deploy.base.session import (
    MissionClock,
    direct,
    on_stop_signals,
    open_session,
    read_clocks,
    write_ready,
)
from world import parts, reports
from world.bearing_sensor import UndefinedBearing, bearing_rng, measure
from world.mocap import MocapParams, capture, mocap_rng
from world.parts import BearingChannel, Emulated, Pending, Reject, Snapshot
from world.reports import NAME, ROLE

MAX_CATCHUP_S: Final = 0.25
"""Longest lateness [s] made up with extra dynamics steps; beyond it the stall is skipped."""
METRICS_PERIOD_S: Final = 1.0
RECORD_HZ: Final = 10.0


@dataclass(frozen=True, slots=True)
class Settings:
    """Process options besides the config: where to write, when t = 0 was, recording id."""

    run_dir: Path
    epoch: float
    ready_file: Path | None = None
    recording_id: str | None = None
    open_timeout_s: float = 10.0


def settings_from_args(args: Any) -> Settings:
    return Settings(
        run_dir=args.run_dir,
        epoch=args.epoch if args.epoch is not None else time.time(),
        ready_file=args.ready_file,
        recording_id=args.recording_id,
    )


class World:
    """Everything the loop owns; one handler per input of the inbox (:attr:`handlers`)."""

    def __init__(
        self,
        cfg: DeployConfig,
        settings: Settings,
        session: Any,
        emulated: list[Emulated],
        inbox: Inbox,
        resume: Snapshot | None = None,
    ) -> None:
        self.cfg = cfg
        self.settings = settings
        self.session = session
        self.emulated = emulated
        self.inbox = inbox
        self.p = wire.prefix(cfg.fleet.name)
        self.n = cfg.fleet.n
        self.real = tuple(sorted(r.agent for r in cfg.vehicles.real))
        self.by_agent = {em.agent: em for em in emulated}
        # Send only the frames the router's pose throttle passes; vehicle i starts at frame
        # (i - 1) mod k so a frame wakes N/k agents, not N at once.
        self.pose_every = cfg.rates.pose_every
        self.clock = MissionClock(settings.epoch)  # the fleet's time: the wall clock
        self.seq0 = 0 if resume is None else resume.first_seq(self.clock.now(), cfg.rates.mocap_hz)
        self.last_seq = self.seq0
        self.snapshot_path = settings.run_dir / parts.SNAPSHOT_FILE
        settings.run_dir.mkdir(parents=True, exist_ok=True)
        self._next_snapshot = -math.inf
        for em in emulated:
            em.next_seq = self.seq0 + (em.agent - 1) % self.pose_every
        self.target = (cfg.target.x, cfg.target.y)
        s = cfg.sensors
        self.mocap_params = MocapParams(s.mocap_noise_std_m, s.mocap_dropout_p, s.mocap_latency_s)
        self.mocap_rng = mocap_rng(cfg.initial.seed)
        self.bearing = {
            i: BearingChannel(
                bearing_rng(cfg.initial.seed, i),
                DelayLine(LinkModel(cfg.links.bearing.model(), cfg.links.rng("bearing", i))),
            )
            for i in range(1, self.n + 1)
        }
        self.bearing_pattern = wire.bearing_key(self.p, "*")
        self.pose_pattern = wire.pose_key(self.p, "*")
        self.real_pose: dict[int, wire.Pose] = {}
        self.counts: Counter[str] = Counter()
        self.pose_refusals = Refusals()  # lab poses refused as implausible
        self.rejected: Counter[str] = Counter()
        self.last_reject = ""
        self.frames = 0
        self.entities: list[Any] = []
        self.metrics_pub: Any = None
        self.vehicle_pubs: dict[int, Any] = {}
        self.handlers: dict[str, Callable[[Any], None]] = {
            "query": self._on_query,
            "pose": self._on_real_pose,
            "clock": self._on_clock,
        }
        self.offset = self.clock.now() - time.monotonic()  # mission time = monotonic + offset
        self.t_state = time.monotonic() + self.offset
        self.recording = Recording(settings.run_dir, "world", settings.recording_id)
        tg = cfg.target  # the true D* circle, for the agents' circles about x̂ to be read against
        self.recording.static(
            "world/target/circle", "LineStrips3D", [circle((tg.x, tg.y), cfg.fleet.d_star, tg.z)]
        )
        self.stats = parts.TickStats(time.monotonic(), time.process_time())
        self.last_metrics: dict[str, wire.MetricValue] = {}
        self._next_metrics = self._next_record = 0.0  # set by run()
        self._vehicle_metrics: list[int] = []  # agents whose metrics are still due this period

    def declare(self) -> None:
        s, p, sink, qos = self.session, self.p, self.inbox.sink, self.cfg.zenoh.qos
        for em in self.emulated:
            em.publisher = declare_publisher(s, wire.pose_key(p, em.agent), "pose", qos)
        self.metrics_pub = s.declare_publisher(wire.metrics_key(p, ROLE, NAME))
        for i in range(1, self.n + 1):
            self.vehicle_pubs[i] = s.declare_publisher(wire.metrics_key(p, ROLE, f"vehicle-{i}"))
        self.entities += [
            *(em.publisher for em in self.emulated),
            s.declare_queryable(self.bearing_pattern, direct(sink("query"))),
            s.declare_queryable(wire.clock_key(p, "*"), direct(sink("clock")), complete=True),
            # a real pose is looked at by the next bearing query: no wake-up
            *(
                s.declare_subscriber(wire.pose_key(p, i), direct(sink("pose", wake=False)))
                for i in self.real
            ),
            self.metrics_pub,
            *self.vehicle_pubs.values(),
            s.liveliness().declare_token(wire.alive_key(p, ROLE, NAME)),
        ]

    def ready_info(self) -> dict[str, Any]:
        return {
            "role": ROLE,
            "prefix": self.p,
            "vehicles": {str(em.agent): em.vehicle.port for em in self.emulated},
            "real": list(self.real),
            "world_hz": self.cfg.rates.world_hz,
            "mocap_hz": self.cfg.rates.mocap_hz,
        }

    def close(self) -> None:
        """Finalize held queries, undeclare every entity, close the sockets and the recording."""
        for ch in self.bearing.values():
            for pending in ch.line.pop_due(math.inf):
                pending.release()
        while items := self.inbox.drain():
            for kind, item, _ in items:
                if kind != "pose":
                    item.drop()
        for entity in reversed(self.entities):
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        self.entities.clear()
        self.recording.close()

    def run(self) -> None:
        """Tick at ``world_hz`` until a stop is requested."""
        dt = 1.0 / self.cfg.rates.world_hz
        max_steps = max(1, int(MAX_CATCHUP_S / dt))
        vehicles = [em.vehicle for em in self.emulated]
        sockets = parts.VehicleSockets(vehicles)
        every = self.cfg.rates.world_hz / self.cfg.rates.mocap_hz  # ticks per mocap frame
        gc.freeze()  # start-up objects leave the collector's generations: shorter gen-2 pauses
        t0 = time.monotonic()
        mission0 = t0 + self.offset
        self.stats = parts.TickStats(t0, time.process_time())
        self._next_metrics = t0
        self._next_record = mission0
        k = 0  # the vehicles' state is that of tick k: mission time mission0 + k dt
        next_frame = every  # tick index of the next mocap frame; frame 0 is tick 0
        self._capture(mission0, 0)
        self._tick_work(mission0, t0)
        deadline = t0 + dt
        while not self.inbox.stop:
            self.inbox.wait(deadline - time.monotonic())  # select(2): microsecond timeouts
            if self._drain():
                self._flush_bearings(self._mission_now())
            pair = read_clocks(self.clock.now)  # None: preempted between the reads
            step = 0.0
            if pair is not None:
                t0, self.offset, step = parts.reanchor(t0, self.offset, *pair)
            now = time.monotonic()
            if step:  # the wall clock stepped (a suspended VM, NTP): follow it
                self.stats.clock_step(step)
                deadline = t0 + (k + 1) * dt
            if now < deadline or self.inbox.stop:
                continue
            sockets.read(now + self.offset)
            steps = max(k + 1, int((now - t0) / dt)) - k  # ticks due, >= 1
            skipped = max(0, steps - max_steps)
            if skipped:  # a stall: time jumps, the vehicles stand still through it
                k += skipped
                next_frame = (math.floor(k / every + 1e-6) + 1) * every
            for _ in range(steps - skipped):
                t_step = mission0 + k * dt
                for v in vehicles:
                    v.step(t_step, dt)  # the state of tick k -> that of tick k + 1
                k += 1
                if k + 1e-6 >= next_frame:  # frames of catch-up steps are not lost
                    seq = math.floor(k / every + 1e-6)
                    self._capture(mission0 + k * dt, seq)
                    next_frame = (seq + 1) * every
            self.stats.record(now - deadline, steps - skipped, skipped, dt)
            self._tick_work(mission0 + k * dt, now)
            deadline = t0 + (k + 1) * dt

    def _tick_work(self, t: float, now: float) -> None:
        """Everything but the dynamics and the captures, at the tick's mission time ``t`` [s]."""
        self.t_state = t
        self._drain()
        self._flush_mocap(t)
        self._flush_bearings(self._mission_now())
        for em in self.emulated:
            em.vehicle.send_telemetry(t)
        if self.recording.enabled and t >= self._next_record:
            self._record(t)
            self._next_record = t + 1.0 / RECORD_HZ
        if t >= self._next_snapshot:
            parts.write_snapshot(
                self.snapshot_path, self.settings.epoch, t, self.last_seq, self.emulated
            )
            self._next_snapshot = t + 1.0 / parts.SNAPSHOT_HZ
        if now >= self._next_metrics:
            self._publish_metrics(time.monotonic())
            self._next_metrics = max(self._next_metrics + METRICS_PERIOD_S, now)
        elif self._vehicle_metrics:
            self._publish_vehicle_metrics()

    def _on_clock(self, query: zenoh.Query) -> None:
        """A read of the world's mission clock (agents synchronise to it before t = 0)."""
        with query, contextlib.suppress(zenoh.ZError):
            query.reply(query.key_expr, wire.encode(wire.ClockReading(self._mission_now())))

    def _mission_now(self) -> float:
        """Mission time [s] now (wall clock): the link time of the bearing replies."""
        return time.monotonic() + self.offset

    def _drain(self) -> int:
        """Hand every waiting input to its handler; returns how many there were."""
        n = 0
        while items := self.inbox.drain():
            n += len(items)
            for kind, item, _ in items:
                self.handlers[kind](item)
        return n

    def _capture(self, t: float, seq: int) -> None:
        """Mocap frame ``seq`` (the frame's index in the mocap schedule) at mission time ``t``,
        numbered from ``seq0``."""
        if not self.emulated:
            return
        seq = self.last_seq = self.seq0 + seq
        truth = np.array([em.vehicle.state.position for em in self.emulated])
        frame = capture(t, truth, self.mocap_params, self.mocap_rng)
        self.frames += 1
        rows, kept = frame.positions.tolist(), frame.kept.tolist()
        every = self.pose_every
        for j, em in enumerate(self.emulated):
            em.captured += 1
            if not kept[j]:
                em.dropped += 1
                continue
            if seq < em.next_seq:  # a frame the router's throttle would drop: not sent at all
                em.thinned += 1
                continue
            x, y, z = rows[j]
            pose = wire.encode(wire.Pose(em.agent, t, x, y, z, seq))
            if em.line.push(frame.t_release, pose):  # lost on the link: the next frame goes
                em.next_seq = seq + every

    def _flush_mocap(self, t: float) -> None:
        """Publish the poses whose link delivers them by mission time ``t`` [s]."""
        for em in self.emulated:
            for payload in em.line.pop_due(t):
                em.publisher.put(payload)
                em.published += 1

    def _on_query(self, query: Any) -> None:
        """Measure for the query's agent now; the reply enters the link at the handling time
        (wall mission time, so a delayed reply is never early)."""
        self.counts["bearing.queries"] += 1
        try:
            agent = self._request_agent(query)
            t_pos, y = self._position_of(agent, self.t_state)
            noise = self.cfg.sensors.bearing_noise_std_rad
            phi = measure(self.target, y, noise, self.bearing[agent].rng)
        except UndefinedBearing as exc:
            self._reject(query, "at_target", str(exc))
            return
        except (Reject, wire.WireError) as exc:
            self._reject(query, exc.reason, exc.detail)
            return
        key = wire.bearing_key(self.p, agent)
        pending = Pending(query, key, wire.encode(wire.Bearing(agent, t_pos, phi[0], phi[1])))
        ch = self.bearing[agent]
        pending.copies = ch.line.push(self._mission_now(), pending)
        if pending.copies == 0:
            ch.lost += 1
            query.drop()

    def _request_agent(self, query: Any) -> int:
        agent = wire.agent_of_key(str(query.key_expr), self.bearing_pattern)
        if agent > self.n:
            raise wire.WireError("bad_agent", f"agent {agent} is not in 1..{self.n}")
        payload = query.payload
        data = payload.to_bytes() if payload is not None else b""
        if data:
            req = wire.decode(data, wire.BearingRequest)
            if req.agent != agent:
                raise wire.WireError(
                    "bad_agent", f"request for agent {req.agent} on the key of agent {agent}"
                )
        return agent

    def _position_of(self, agent: int, t: float) -> tuple[float, tuple[float, float]]:
        """(time [s], planar position [m; world ENU]) of agent ``agent``'s real position."""
        em = self.by_agent.get(agent)
        if em is not None:
            x, y, _ = em.vehicle.state.position
            return t, (x, y)
        pose = self.real_pose.get(agent)
        if pose is None:
            raise Reject("no_pose", f"no mocap pose of real vehicle {agent} received yet")
        return pose.t, (pose.x, pose.y)

    def _reject(self, query: Any, reason: str, detail: str) -> None:
        detail = detail[: wire.STR_MAX]
        self.counts["bearing.rejected"] += 1
        self.rejected[reason] += 1
        self.last_reject = f"{reason}: {detail}"[: wire.STR_MAX]
        try:
            query.reply_err(wire.encode(wire.ErrorReply(reason, detail)))
        except zenoh.ZError:
            self.counts["bearing.failed_replies"] += 1
        finally:
            query.drop()

    def _flush_bearings(self, t: float) -> None:
        for ch in self.bearing.values():
            for pending in ch.line.pop_due(t):
                try:
                    pending.query.reply(pending.key, pending.payload)
                    ch.replies += 1
                except zenoh.ZError:
                    self.counts["bearing.failed_replies"] += 1
                pending.release()

    def _on_real_pose(self, sample: Any) -> None:
        try:
            agent = wire.agent_of_key(str(sample.key_expr), self.pose_pattern)
            if sample.kind != zenoh.SampleKind.PUT:
                raise wire.WireError("wrong_kind", "delete on a pose key")
            pose = wire.decode(sample.payload.to_bytes(), wire.Pose)
            if pose.agent != agent:
                raise wire.WireError("bad_agent", f"pose of {pose.agent} on the key of {agent}")
        except wire.WireError:
            self.counts["real.poses_rejected"] += 1
            return
        now = self._mission_now()
        refusal = pose_refusal(pose, now, self.cfg.plausibility.max_skew_s)
        if refusal is not None:  # a lab pose from the future: never taken
            self.counts[f"real.poses_refused.{refusal.reason}"] += 1
            if (line := self.pose_refusals.add(now, refusal)) is not None:
                print(f"world: {line}", file=sys.stderr, flush=True)
            return
        self.counts["real.poses"] += 1
        self.real_pose[agent] = pose

    def _record(self, t: float) -> None:
        if self.emulated:
            labels = [str(em.agent) for em in self.emulated]
            truth = [list(em.vehicle.state.position) for em in self.emulated]
            self.recording.log(t, "world/vehicles", "Points3D", truth, labels=labels)
        tg = self.cfg.target
        self.recording.log(t, "world/target", "Points3D", [[tg.x, tg.y, tg.z]])

    def _publish_metrics(self, now: float) -> None:
        """``world/main`` now; the vehicles' messages follow a few per tick."""
        self.last_metrics = reports.main_values(self, now)
        self.metrics_pub.put(wire.encode(wire.Metrics(ROLE, NAME, time.time(), self.last_metrics)))
        self._vehicle_metrics = list(self.vehicle_pubs)[::-1]  # popped from the end: 1, 2, ...

    def _publish_vehicle_metrics(self) -> None:
        """The next ``world/vehicle-<i>`` messages, all within half the metrics period."""
        ticks = max(1.0, 0.5 * METRICS_PERIOD_S * self.cfg.rates.world_hz)
        for _ in range(math.ceil(len(self.vehicle_pubs) / ticks)):
            if not self._vehicle_metrics:
                return
            agent = self._vehicle_metrics.pop()
            values = reports.vehicle_values(self, agent)
            self.vehicle_pubs[agent].put(
                wire.encode(wire.Metrics(ROLE, f"vehicle-{agent}", time.time(), values))
            )


def main(conf: Any, cfg: DeployConfig, settings: Settings) -> int:
    """Run the world until SIGINT or SIGTERM; returns the exit status."""
    realtime.apply(cfg.sched.fifo_priority, "world")  # first: Zenoh's threads inherit it
    zenoh.init_log_from_env_or("error")
    if cfg.rates.mocap_hz > cfg.rates.world_hz:
        print(
            f"config error: rates.mocap_hz = {cfg.rates.mocap_hz}: expected a number <= "
            f"rates.world_hz ({cfg.rates.world_hz})",
            file=sys.stderr,
        )
        return 2
    ready = settings.ready_file
    if ready is not None:
        ready.unlink(missing_ok=True)
    inbox = Inbox()

    restore_signals = on_stop_signals(inbox.request_stop)
    try:
        with contextlib.ExitStack() as stack:
            stack.callback(inbox.close)
            resume = parts.read_snapshot(settings.run_dir / parts.SNAPSHOT_FILE, settings.epoch)
            try:
                emulated = parts.bind_vehicles(cfg, resume.states if resume else None)
            except OSError as exc:
                print(f"world: {exc}", file=sys.stderr)
                return 1
            for em in emulated:
                stack.callback(em.vehicle.close)
            try:
                session = stack.enter_context(open_session(conf, settings.open_timeout_s))
            except zenoh.ZError as exc:
                print(f"world: cannot open the Zenoh session: {exc}", file=sys.stderr)
                return 1
            world = World(cfg, settings, session, emulated, inbox, resume)
            stack.callback(world.close)
            world.declare()
            write_ready(ready, world.ready_info())
            world.run()
            reports.write_metrics(settings.run_dir, reports.final_metrics(world))
    finally:
        restore_signals()
        if ready is not None:
            ready.unlink(missing_ok=True)
    return 0
