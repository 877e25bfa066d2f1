"""The radio bridge process: one per radio, serving several vehicles as one Crazyradio serves
several Crazyflies (velocity commands in over Zenoh, MAVLink setpoints out over UDP).

Zenoh callbacks and signal handlers only enqueue into the inbox; one loop ``select``s over the
vehicle sockets and the inbox until the next due time.  A failed OFFBOARD start-up is retried;
on SIGINT/SIGTERM every vehicle heard from gets MAV_CMD_NAV_LAND (rather than hovering through
its 2 s failsafe first).  Latency: mission time when a command's first setpoint leaves minus
its ``pose_t``."""

from __future__ import annotations

import contextlib
import logging
import math
import selectors
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Final

from deploy.base import realtime, wire
from deploy.base.config import DeployConfig, RadioSection
from deploy.base.inbox import Inbox
from deploy.base.plausibility import Refusals, command_refusal, omega_max, speed_limit
from deploy.base.recording import Recording, record_vehicle
from deploy.base.session import FleetClock, MissionClock, write_ready
from radio import reports
from radio.served_vehicle import Vehicle, open_vehicle
from radio.startup import LinkState
from radio.supervision import supervise_engage, supervise_startup
from radio.watchdog import Action, LatencyWindow, Stream, WatchdogParams

log = logging.getLogger("radio")

ROLE: Final = "radio"
MAX_BACKLOG: Final = 8192  # Inbox entries beyond which new commands are dropped (and counted).
_LAND_ID: Final = 21  # MAV_CMD_NAV_LAND
MAX_SPEED: Final = 1e3  # Largest accepted |vx|, |vy|, |vz| of a command [m/s]; beyond: junk.
MAX_TIME: Final = 1e9  # Largest accepted |t|, |pose_t| of a command [s, mission time].


@dataclass(frozen=True, slots=True)
class Settings:
    """What one bridge serves and how; times [s], ``epoch`` the wall time of mission t = 0."""

    cfg: DeployConfig
    name: str
    epoch: float
    run_dir: Path = Path(".")
    ready_file: Path | None = None
    recording_id: str | None = None
    watchdog: WatchdogParams = field(default_factory=WatchdogParams)
    startup_timeout_s: float = 10.0
    startup_retry_s: float = 1.0
    engage_setpoints: int = 3
    status_period_s: float = 0.1
    """How often each vehicle's status is looked at; published on a change, else every
    ``status_refresh_s``."""
    status_refresh_s: float = 1.0
    metrics_period_s: float = 1.0
    shutdown_timeout_s: float = 2.0
    open_timeout_s: float = 10.0

    @property
    def radio(self) -> RadioSection:
        for radio in self.cfg.radios:
            if radio.name == self.name:
                return radio
        names = ", ".join(r.name for r in self.cfg.radios)
        raise KeyError(f"no radio named {self.name!r} in the config (radios: {names})")


Publish = Callable[[str, bytes], None]
Latest = dict[int, tuple[Vehicle, wire.VelocityCommand]]


class Bridge:
    """The loop of one radio over its vehicles; Zenoh only through ``publish(key, payload)``
    and the inbox's ``("cmd", (agent, sample))`` items."""

    ROLE: ClassVar[str] = ROLE

    def __init__(self, settings: Settings, publish: Publish, inbox: Inbox) -> None:
        self.s = settings
        self.radio = settings.radio
        self.p = settings.cfg.key_prefix
        self._publish = publish
        self.inbox = inbox
        self.fleet_clock = FleetClock(MissionClock(settings.epoch))
        self.clock: Callable[[], float] = self.fleet_clock
        self.latency = LatencyWindow()
        """Pose-to-setpoint latencies of setpoints sent from the mission's start (t = 0) on."""
        self.latency_before_start = LatencyWindow()
        """The same, before the start: while the fleet's processes are still starting."""
        self.inbox_wait = LatencyWindow()
        """From a Zenoh callback's enqueue to the loop's handling [s]."""
        self.rec = Recording(settings.run_dir, f"radio-{settings.name}", settings.recording_id)
        self.telemetry_poses = settings.cfg.vehicles.pose_source == "telemetry"
        self.counts = dict.fromkeys(
            ("bad_commands", "wrong_agent", "superseded", "loop_iterations", "off_ring"), 0
        )
        self.ring_version = 0  # of the cloud's ring (membership): 0, all agents on it
        cfg = settings.cfg
        self.max_skew = cfg.plausibility.max_skew_s
        u_max = cfg.fleet.d_star * omega_max(cfg.fleet.kappa, cfg.fleet.alpha)  # (8b)
        self.v_limit = speed_limit(cfg.vehicles.v_max, cfg.plausibility.speed_margin, u_max)
        self.refusals = Refusals()  # implausible commands, by reason (counts["refused.<reason>"])
        self.vehicles: list[Vehicle] = []
        self.by_agent: dict[int, Vehicle] = {}
        self.selector = selectors.DefaultSelector()
        self.selector.register(inbox.fileno(), selectors.EVENT_READ, None)
        self.started_at = 0.0
        self._status_k = 0  # the vehicle whose status is looked at next, at _status_next
        self._status_next = 0.0
        self.ready_written = False
        self.gave_up = False  # no vehicle came up: the ready file stays, listing the failures
        self.stopping = False
        self._cpu = (time.process_time(), time.monotonic())
        self.cpu_percent = 0.0
        watchdog = settings.watchdog
        try:
            for agent in self.radio.agents:
                v = open_vehicle(cfg, self.radio, watchdog, agent, self.clock, self._record_latency)
                self.vehicles.append(v)
                self.by_agent[agent] = v
                self.selector.register(v.link.fileno(), selectors.EVENT_READ, v)
        except BaseException:
            self.close()
            raise

    def run(self) -> int:
        """Serve until a stop is requested; returns the exit status."""
        now = self.started_at = self.clock()
        for v in self.vehicles:
            v.link.start_offboard(now)
            self.service(v, now)
        self._status_next = now
        next_metrics = now + self.s.metrics_period_s
        deadline = now + self.s.startup_timeout_s
        while True:
            wake = min(self._status_next, next_metrics, self._next_vehicle_due())
            if not self.ready_written:
                wake = min(wake, deadline)
            self._select(wake)
            now = self.clock()
            self.counts["loop_iterations"] += 1
            if self._drain_inbox(now):
                break
            self._service_due(now)
            if now >= self._status_next:
                self._publish_due_statuses(now)
            if now >= next_metrics:
                msg = wire.Metrics(ROLE, self.s.name, time.time(), reports.metrics(self))
                self._publish(wire.metrics_key(self.p, ROLE, self.s.name), wire.encode(msg))
                next_metrics += self.s.metrics_period_s
                if next_metrics <= now:  # a stall is not made up
                    next_metrics = now + self.s.metrics_period_s
            if not self.ready_written and self._check_ready(now, deadline):
                self._shutdown()
                return 1
            self.rec.send_due(now)  # the setpoints of this turn are out
        self._shutdown()
        return 0

    def _next_vehicle_due(self) -> float:
        return min((v.due for v in self.vehicles), default=math.inf)

    def _service_due(self, now: float) -> None:
        for v in self.vehicles:
            if v.readable or v.woken or v.due <= now:
                self.service(v, now)

    def _select(self, wake: float) -> None:
        """Wait until ``wake`` [s, mission time] for the inbox or a socket; mark the readable."""
        for key, _ in self.selector.select(max(0.0, wake - self.clock())):
            if key.data is None:
                self.inbox.clear_wake()
            else:
                key.data.readable = True

    def _drain_inbox(self, now: float) -> bool:
        """Handle the queued commands; True if a stop was requested.  Of several new commands
        waiting for one vehicle only the newest is sent (the others are ``superseded``)."""
        latest: Latest = {}
        while items := self.inbox.drain():
            for kind, item, arrived in items:
                if kind == "ring":
                    self.on_ring(item.payload.to_bytes(), now)
                    continue
                agent, sample = item
                self.inbox_wait.add(time.perf_counter() - arrived)
                self.on_command(agent, sample.payload.to_bytes(), now, latest)
        for v, cmd in latest.values():
            self._apply(v, cmd, now)
        return self.inbox.stop

    def on_command(self, agent: int, payload: bytes, now: float, latest: Latest) -> None:
        """One command's payload from agent ``agent``'s key: checked, then kept as the newest
        of its vehicle in ``latest``, or pushed through the command link."""
        try:
            cmd = wire.decode(payload, wire.VelocityCommand)
        except wire.WireError as exc:
            self.counts["bad_commands"] += 1
            log.warning("agent %s: bad command dropped: %s", agent, exc)
            return
        if not plausible(cmd):
            self.counts["bad_commands"] += 1
            log.warning("agent %s: implausible command dropped: %s", agent, cmd)
            return
        v = self.by_agent.get(agent)
        if v is None or cmd.agent != v.agent:
            self.counts["wrong_agent"] += 1
            return
        refusal = command_refusal(cmd, now, self.max_skew, self.v_limit)
        if refusal is not None:  # never reaches the watchdog: cannot make later commands old
            key = f"refused.{refusal.reason}"
            self.counts[key] = self.counts.get(key, 0) + 1
            if (line := self.refusals.add(now, refusal)) is not None:
                log.warning("agent %s: %s", agent, line)
            return
        if v.off_ring:  # its vehicle lands; commands count again once the agent is let in
            self.counts["off_ring"] += 1
            return
        if v.commands is None:
            waiting = latest.get(v.agent)
            if v.watchdog.is_old(cmd.seq):
                self._apply(v, cmd, now)  # the watchdog drops it, and counts it
            elif waiting is not None and cmd.seq <= waiting[1].seq:
                self.counts["superseded"] += 1  # a newer one waits already
            else:
                self.counts["superseded"] += int(waiting is not None)
                latest[v.agent] = (v, cmd)
        else:
            v.commands.push(now, cmd)
        v.woken = True

    def on_ring(self, payload: bytes, now: float) -> None:
        """The cloud's ring (membership): the vehicle of an agent taken off it is landed (a
        vehicle out of the formation must not stand on the circle) and its commands are
        dropped; once the agent is let in again, its commands re-engage OFFBOARD
        (:func:`radio.supervision.supervise_engage`) and it climbs back."""
        try:
            ring = wire.decode(payload, wire.RingState)
        except wire.WireError as exc:
            self.counts["bad_commands"] += 1
            log.warning("bad ring dropped: %s", exc)
            return
        if ring.version <= self.ring_version:
            return
        self.ring_version = ring.version
        for v in self.vehicles:
            off = v.agent not in ring.members
            if off == v.off_ring:
                continue
            v.off_ring = off
            done = "commands dropped" if off else "commands taken"
            if off and v.ready_once:  # (one still starting up is only held on the ground)
                v.link.commander.send_notify_setpoint_stop()
                v.link.land(now)
                done = "LAND sent"
            where = "off the ring" if off else "on the ring again"
            self._event(v, now, f"{where} (version {ring.version}): {done}")
            v.woken = True

    def _apply(self, v: Vehicle, cmd: wire.VelocityCommand, now: float) -> None:
        before = v.watchdog.state
        if v.watchdog.on_command(cmd.seq, now) is Action.NONE:
            return
        v.transport.tag = cmd.pose_t
        v.link.commander.send_velocity_world_setpoint(cmd.vx, cmd.vy, cmd.vz, 0.0)
        if before is not Stream.FRESH:
            self._event(v, now, f"stream {before.value} -> fresh (seq {cmd.seq})")
        if self.rec.enabled:
            base = f"radio/{self.s.name}/cmd/{v.agent}"
            self.rec.series(now, f"{base}/vx", cmd.vx)  # one sample per command: buffered
            self.rec.series(now, f"{base}/vy", cmd.vy)

    def service(self, v: Vehicle, now: float) -> None:
        """Everything due for one vehicle at ``now``, then its next due time."""
        link, t = v.link, v.transport
        v.woken = False
        if v.readable or t.input_due(now):
            v.readable = False
            link.poll(now)
            self._observe(v, now)
        if self.stopping:
            link.keepalive(now)
            t.flush(now)
            v.due = min(link.next_wakeup(now), t.next_due())
            return
        if v.commands is not None:
            for cmd in v.commands.pop_due(now):
                self._apply(v, cmd, now)
        self._watchdog(v, now)
        link.keepalive(now)
        supervise_startup(v, now, self.s.startup_retry_s, self._event)
        supervise_engage(v, now, self.s.engage_setpoints, self.s.startup_retry_s, self._event)
        t.flush(now)
        v.due = self._next_due(v, now)

    def _watchdog(self, v: Vehicle, now: float) -> None:
        """The watchdog's verdict on the age of the vehicle's last command."""
        action = v.watchdog.tick(now)
        if action is Action.HOLD:
            v.transport.tag = None
            v.link.commander.send_stop_setpoint()
            self._event(v, now, "stream fresh -> holding (command stale)")
        elif action is Action.STOP:
            v.transport.tag = None
            v.link.commander.send_notify_setpoint_stop()
            self._event(v, now, "stream -> stopped (no command: vehicle failsafe takes over)")

    @staticmethod
    def _next_due(v: Vehicle, now: float) -> float:
        dues = [v.link.next_wakeup(now), v.transport.next_due(), v.watchdog.next_deadline()]
        if v.commands is not None:
            dues.append(v.commands.next_due())
        if v.link.state is LinkState.FAILED and v.watchdog.state is not Stream.STOPPED:
            dues.append(v.retry_at)
        return min(due for due in dues if due is not None)

    def _observe(self, v: Vehicle, now: float) -> None:
        link = v.link
        if link.heartbeat is not v.heartbeat:
            v.heartbeat = link.heartbeat
            v.heard_at = now
        pose = link.pose
        if pose is not v.pose and pose is not None:
            v.pose = pose
            v.heard_at = now
            if self.telemetry_poses:
                x, y, z = pose.position_enu
                msg = wire.Pose(v.agent, now, x, y, z, v.pose_seq)
                v.pose_seq += 1
                self._publish(wire.pose_key(self.p, v.agent), wire.encode(msg))

    def _check_ready(self, now: float, deadline: float) -> bool:
        """Write the ready file when due; True if the bridge must give up (none came up)."""
        ready = [v.agent for v in self.vehicles if v.ready_once]
        if len(ready) < len(self.vehicles) and now < deadline:
            return False
        failures = {
            str(v.agent): v.failure or f"not ready ({v.link.state.value})"
            for v in self.vehicles
            if not v.ready_once
        }
        give_up = bool(self.vehicles) and not ready
        if give_up:
            log.error("radio %s: no vehicle came up: %s", self.s.name, failures)
        elif failures:
            log.warning("radio %s: ready with failures: %s", self.s.name, failures)
        # also when giving up: the launcher reads the failures from it and names the key
        write_ready(
            self.s.ready_file,
            {
                "role": ROLE,
                "name": self.s.name,
                "ready": ready,
                "failures": failures,
                "startup_s": round(now - self.started_at, 3),
            },
        )
        self.ready_written = not give_up
        self.gave_up = give_up
        return give_up

    def _publish_due_statuses(self, now: float) -> None:
        """The statuses due at ``now``: vehicle k of n at phase k / n of ``status_period_s``, so
        no turn of the loop holds its setpoints behind every status; a stall is not made up."""
        n = len(self.vehicles)
        if not n:
            self._status_next = math.inf
            return
        period = self.s.status_period_s
        for _ in range(n):
            if now < self._status_next:
                break
            v = self.vehicles[self._status_k]
            self._status_k = (self._status_k + 1) % n
            self._status_next += period / n
            self._status_of(v, now, now >= v.refresh_at)
        if now - self._status_next > period:
            self._status_next = now + period / n

    def _status_of(self, v: Vehicle, now: float, refresh: bool) -> None:
        """Vehicle ``v``'s status: published if ``refresh`` or if what it tells the agents
        changed since the last one published."""
        status = reports.vehicle_status(v, now)
        said = wire.status_says(status)
        if refresh or said != v.last_published:
            v.last_published = said
            v.refresh_at = now + self.s.status_refresh_s
            self._publish(wire.status_key(self.p, v.agent), wire.encode(status))
        report = (status.armed, status.mode, status.link_ok, v.watchdog.state)
        if report != v.last_report:
            v.last_report = report
            state = (status.armed, status.mode, status.link_ok, status.stream, v.link.state.value)
            record_vehicle(self.rec, now, v.agent, *state)  # buffered: out after the setpoints
            text = f"armed={status.armed} mode={status.mode} link_ok={status.link_ok}"
            self._event(v, now, f"status {text} stream={status.stream}")

    def _record_latency(self, value: float, flying: bool) -> None:
        (self.latency if flying else self.latency_before_start).add(value)

    def cpu_percent_now(self) -> float:
        """CPU use [% of one core] since the last call."""
        cpu, wall = time.process_time(), time.monotonic()
        cpu0, wall0 = self._cpu
        if wall - wall0 > 0.0:
            self.cpu_percent = 100.0 * (cpu - cpu0) / (wall - wall0)
        self._cpu = (cpu, wall)
        return self.cpu_percent

    def _event(self, v: Vehicle, now: float, text: str, warn: bool = False) -> None:
        (log.warning if warn else log.info)("t=%.3f agent %d: %s", now, v.agent, text)
        self.rec.text(now, f"radio/{self.s.name}/vehicle/{v.agent}", text)

    def _shutdown(self) -> None:
        """LAND every vehicle that has been heard from, stop streaming, wait for the ACKs; a
        stop requested from now on cuts the wait short."""
        self.stopping = True
        self.inbox.stop = False
        now = self.clock()
        for v in self.vehicles:
            v.link.commander.send_notify_setpoint_stop()
            if v.heartbeat is not None:
                v.land_sent = v.link.outcomes.get(_LAND_ID)
                v.landing = True
                v.link.land(now)
                self._event(v, now, "shutdown: LAND sent, streaming stopped")
            self.service(v, now)
        deadline = now + self.s.shutdown_timeout_s
        while now < deadline and self._landing(now):
            self._select(min(deadline, self._next_vehicle_due()))
            now = self.clock()
            while self.inbox.drain():  # commands are not acted on while landing
                pass
            if self.inbox.stop:
                break
            self._service_due(now)
        for v in self.vehicles:
            self._status_of(v, now, refresh=True)
        reports.write_final(self)

    def _landing(self, now: float) -> bool:
        """Notes the LANDs answered; True while one is not, or a delayed frame is still due."""
        for v in self.vehicles:
            if not v.landing:
                continue
            outcome = v.link.outcomes.get(_LAND_ID)
            if outcome is not v.land_sent:
                v.landing = False
                self._event(v, now, f"shutdown: {outcome.describe() if outcome else 'LAND'}")
        return any(
            v.landing or (v.transport.out_line is not None and len(v.transport.out_line))
            for v in self.vehicles
        )

    def close(self) -> None:
        for v in self.vehicles:
            v.link.close()
        self.selector.close()
        self.rec.close()


def plausible(cmd: wire.VelocityCommand) -> bool:
    """Velocities within :data:`MAX_SPEED` and times within :data:`MAX_TIME` (the wire schema
    only asks for finite numbers)."""
    speeds, times = (cmd.vx, cmd.vy, cmd.vz), (cmd.t, cmd.pose_t)
    return all(abs(v) <= MAX_SPEED for v in speeds) and all(abs(t) <= MAX_TIME for t in times)


def main(conf: Any, settings: Settings) -> int:
    """Serve the radio until SIGINT or SIGTERM; returns the exit status (0, or 1 if no vehicle
    came up before the start-up deadline)."""
    realtime.apply(settings.cfg.sched.fifo_priority, f"radio {settings.name}")  # threads inherit
    import zenoh

    from deploy.base.qos import declare_publisher
    from deploy.base.session import direct, on_stop_signals, open_session

    zenoh.init_log_from_env_or("error")
    radio = settings.radio
    if settings.ready_file is not None:
        settings.ready_file.unlink(missing_ok=True)
    inbox = Inbox(MAX_BACKLOG)

    restore_signals = on_stop_signals(inbox.request_stop)
    entities: list[Any] = []
    keep_ready_file = False
    try:
        with open_session(conf, settings.open_timeout_s) as session:
            p, qos = settings.cfg.key_prefix, settings.cfg.zenoh.qos
            poses = {wire.pose_key(p, i) for i in radio.agents}
            publishers: dict[str, Any] = {}

            def publish(key: str, payload: bytes) -> None:
                pub = publishers.get(key)
                if pub is None:
                    pub = publishers[key] = (
                        declare_publisher(session, key, "pose", qos)
                        if key in poses
                        else session.declare_publisher(key)
                    )
                pub.put(payload)

            bridge = Bridge(settings, publish, inbox)
            try:
                entities.append(
                    session.liveliness().declare_token(wire.alive_key(p, ROLE, settings.name))
                )
                entities.extend(  # direct: called on Zenoh's thread, no hand-off to Python's
                    session.declare_subscriber(
                        wire.cmd_key(p, i), direct(lambda s, i=i: inbox.put("cmd", (i, s)))
                    )
                    for i in radio.agents
                )
                ring = inbox.sink("ring")  # the ring's membership: off it, land
                entities.append(session.declare_subscriber(wire.ring_key(p), direct(ring)))
                session.get(
                    wire.ring_key(p), direct(lambda r: r.ok is not None and ring(r.ok)), timeout=2.0
                )
                log.info(
                    "radio %s: serving agents %s (%s mode, %.0f Hz)",
                    settings.name,
                    list(radio.agents),
                    radio.mode,
                    radio.setpoint_rate_hz,
                )
                status = bridge.run()
                keep_ready_file = bridge.gave_up
            finally:
                _undeclare([*entities, *publishers.values()])
                bridge.close()
    finally:
        restore_signals()
        inbox.close()
        if settings.ready_file is not None and not keep_ready_file:
            settings.ready_file.unlink(missing_ok=True)
    return status


def _undeclare(entities: Iterable[Any]) -> None:
    for entity in entities:
        with contextlib.suppress(Exception):
            entity.undeclare()
