"""The radio bridge process: one per radio, serving several vehicles the way one Crazyradio
serves several Crazyflies.  Velocity commands come in over Zenoh (and, with
``fastpath.enabled``, as datagrams on a UDP port advertised on ``{p}/fast/cmd/<radio>``:
:mod:`deploy.base.fastpath`), setpoints go out as MAVLink over UDP, one
:class:`radio.vehicle_link.VehicleLink` per vehicle.

Data path of vehicle i (``p`` = the fleet's key prefix, see :mod:`deploy.base.wire`)::

    {p}/radio/cmd/i --> links.command DelayLine --> CommandWatchdog --> Commander
        --> links.mavlink DelayLine (out) --> UDP --> vehicle
    vehicle --> UDP --> links.mavlink DelayLine (in) --> MAVLink parser (VehicleLink)
        --> {p}/radio/status/i (on a change, looked for at 10 Hz; else 1 Hz),
        {p}/mocap/pose/i (pose_source = "telemetry")

Shell discipline: Zenoh callbacks and signal handlers only enqueue (and write one byte to a
wake-up pipe); ONE loop ``select``s over the vehicle sockets and the pipe with the timeout of
the next due time (keep-alive, command retry, watchdog deadline, DelayLine delivery, status or
metrics tick) and does everything else.  A perfect link model (the default) puts no DelayLine
on the path at all.

Policies (pure parts in :mod:`radio.watchdog`):

* start-up: every vehicle runs the OFFBOARD start-up at once (setpoints, then DO_SET_MODE, then
  ARM); a failed start-up is retried every ``startup_retry_s`` and reported (log, metrics, ready
  file).  The ready file is written once every link is READY, or at ``startup_timeout_s`` with
  the failures listed if at least one is; if none is, the process exits with status 1.
* commands: the watchdog table (fresh -> re-stream, stale 0.3 s -> hold, 2 s -> stop streaming
  so the vehicle's own failsafe holds and lands).  A fresh command after the vehicle left
  OFFBOARD or disarmed re-runs the start-up (mode, then arm).  Caveat for real vehicles: this
  also re-takes OFFBOARD after a pilot's mode switch while the agent keeps commanding.
* shutdown (SIGINT / SIGTERM): every vehicle that ever sent a heartbeat gets MAV_CMD_NAV_LAND
  and the setpoint stream stops (``send_notify_setpoint_stop``); the loop keeps running until
  every LAND is answered or ``shutdown_timeout_s`` passes (a second signal cuts it short), then
  the final metrics go to ``<run-dir>/metrics/radio-<name>.json`` and the exit status is 0.
  Landing is chosen over "stop streaming only" because the latter leaves each vehicle hovering
  for the 2 s of its failsafe before it lands anyway.
* latency: for every command, mission time when its first setpoint leaves for the vehicle
  (after any injected MAVLink delay) minus ``VelocityCommand.pose_t``.  Keep-alive re-sends of
  the same command are not samples (their age is the keep-alive policy, not latency).  Samples
  of setpoints sent before the mission's start (mission time 0, while the fleet's processes
  are still starting) are kept apart (``latency_before_start``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import os
import queue
import selectors
import signal
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any, Final

from deploy.base import fastpath, realtime, wire
from deploy.base.config import DeployConfig, RadioSection
from deploy.base.recording import Recording
from deploy.base.session import FleetClock, MissionClock, write_ready
from radio.served_vehicle import Vehicle, open_vehicle
from radio.vehicle_link import LinkState, OffboardStartup
from radio.watchdog import (
    Action,
    LatencyWindow,
    Stream,
    WatchdogParams,
    needs_engage,
    px4_mode_name,
)

log = logging.getLogger("radio")

ROLE: Final = "radio"
MAX_BACKLOG: Final = 8192
"""Inbox entries beyond which new commands are dropped (and counted)."""
LINK_OK_S: Final = 1.5
"""A link is OK while the vehicle was heard (heartbeat or telemetry) this recently [s]."""
_ENGAGE_IDS: Final = (176, 400)  # MAV_CMD_DO_SET_MODE, MAV_CMD_COMPONENT_ARM_DISARM
_LAND_ID: Final = 21  # MAV_CMD_NAV_LAND
_INF: Final = math.inf
MAX_SPEED: Final = 1e3
"""Largest accepted |vx|, |vy|, |vz| of a command [m/s]: beyond it a command is junk (and from
about 3.4e38 on it does not even fit MAVLink's float32 fields)."""
_FAST: Final = "fast"  # the selector's mark of the fast path's socket
MAX_TIME: Final = 1e9
"""Largest accepted |t|, |pose_t| of a command [s, mission time]: beyond it the latency samples
overflow the metrics."""


@dataclass(frozen=True, slots=True)
class Settings:
    """What one bridge serves and how.

    Times [s]; ``epoch`` is the wall-clock time [s since 1970] of mission t = 0.
    """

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
    """How often each vehicle's status is looked at; it is published when what it says to
    the agents (link, armed, mode, stream and since when) changed, else only every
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


# ================================================================ the bridge


class _Inbox:
    """What callbacks and signal handlers hand to the loop, plus a wake-up pipe."""

    def __init__(self) -> None:
        self.items: queue.SimpleQueue[tuple[str, int, bytes, float]] = queue.SimpleQueue()
        self.read_fd, self.write_fd = os.pipe()
        os.set_blocking(self.read_fd, False)
        os.set_blocking(self.write_fd, False)
        self._lock = threading.Lock()
        self.dropped = 0

    def put(self, kind: str, agent: int = 0, payload: bytes = b"") -> None:
        """Enqueue (Zenoh threads, signal handlers); never blocks, never calls Zenoh."""
        if kind == "cmd" and self.items.qsize() >= MAX_BACKLOG:
            with self._lock:
                self.dropped += 1
            return
        self.items.put((kind, agent, payload, time.monotonic()))
        with contextlib.suppress(OSError):  # a full pipe already wakes the loop
            os.write(self.write_fd, b"\0")

    def drain_pipe(self) -> None:
        with contextlib.suppress(OSError):
            while os.read(self.read_fd, 4096):
                pass

    def close(self) -> None:
        os.close(self.read_fd)
        os.close(self.write_fd)


Publish = Callable[[str, bytes], None]


class Bridge:
    """The loop of one radio over its vehicles; Zenoh is reached only through ``publish``
    (key, payload) and the inbox, so the loop itself is transport-agnostic."""

    def __init__(self, settings: Settings, publish: Publish, inbox: _Inbox) -> None:
        self.s = settings
        self.radio = settings.radio
        self.p = settings.cfg.key_prefix
        self._publish = publish
        self.inbox = inbox
        # the fleet's time, following the wall clock's steps (deploy.base.session.FleetClock)
        self.fleet_clock = FleetClock(MissionClock(settings.epoch))
        self.clock: Callable[[], float] = self.fleet_clock
        self.latency = LatencyWindow()
        """Pose-to-setpoint latencies of setpoints sent from the mission's start (t = 0) on."""
        self.latency_before_start = LatencyWindow()
        """The same, before the start: while the fleet's processes are still starting."""
        self.inbox_wait = LatencyWindow()
        """From a Zenoh callback's enqueue to the loop's handling [s] (the bridge's own share)."""
        self.rec = Recording(settings.run_dir, f"radio-{settings.name}", settings.recording_id)
        self.telemetry_poses = settings.cfg.vehicles.pose_source == "telemetry"
        self.counts = dict.fromkeys(
            ("bad_commands", "wrong_agent", "superseded", "loop_iterations"), 0
        )
        self.vehicles: list[Vehicle] = []
        self.by_agent: dict[int, Vehicle] = {}
        self.selector = selectors.DefaultSelector()
        self.selector.register(inbox.read_fd, selectors.EVENT_READ, None)
        # fastpath: the agents' commands as datagrams on a port advertised on Zenoh
        self.fast_sock = None
        self.fast_ad: fastpath.Advertiser | None = None
        self.fast_ready = False
        self.fast_counts = {"commands": 0, "batches": 0}
        self.started_at = 0.0
        self._status_k = 0  # the vehicle whose status is looked at next, at _status_next
        self._status_next = 0.0
        self.ready_written = False
        self.gave_up = False  # no vehicle came up: the ready file stays, listing the failures
        self.stopping = False
        self._cpu = (time.process_time(), time.monotonic())
        self.cpu_percent = 0.0
        try:
            for agent in self.radio.agents:
                v = open_vehicle(
                    settings.cfg, self.radio, settings.watchdog, agent, self.clock,
                    self._record_latency,
                )
                self.vehicles.append(v)
                self.by_agent[agent] = v
                self.selector.register(v.link.fileno(), selectors.EVENT_READ, v)
            if settings.cfg.fastpath.enabled:
                self.fast_sock = fastpath.bind(settings.cfg.fastpath.host)
                self.selector.register(self.fast_sock, selectors.EVENT_READ, _FAST)
                key = wire.fast_cmd_key(self.p, self.s.name)
                self.fast_ad = fastpath.Advertiser(
                    lambda b: self._publish(key, b), fastpath.address_of(self.fast_sock))
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------ loop

    def run(self) -> int:
        """Serve until a stop arrives in the inbox; returns the exit status."""
        now = self.started_at = self.clock()
        for v in self.vehicles:
            v.link.start_offboard(now)
            self._service(v, now)
        next_status = self._status_next = now
        next_metrics = now + self.s.metrics_period_s
        deadline = now + self.s.startup_timeout_s
        while True:
            now = self.clock()
            wake = min(next_status, self._status_next, next_metrics,
                       min((v.due for v in self.vehicles), default=_INF))
            if not self.ready_written:
                wake = min(wake, deadline)
            for key, _ in self.selector.select(max(0.0, wake - now)):
                if key.data is None:
                    self.inbox.drain_pipe()
                elif key.data is _FAST:
                    self.fast_ready = True
                else:
                    key.data.readable = True
            now = self.clock()
            self.counts["loop_iterations"] += 1
            if self._drain_inbox(now):
                break
            for v in self.vehicles:
                if v.readable or v.woken or v.due <= now:
                    self._service(v, now)
            if now >= self._status_next:
                self._publish_due_statuses(now)
            if now >= next_status:
                if self.fast_ad is not None:
                    self.fast_ad.due(time.monotonic())
                next_status = _next_tick(next_status, self.s.status_period_s, now)
            if now >= next_metrics:
                self._publish(wire.metrics_key(self.p, ROLE, self.s.name), self._metrics_bytes())
                next_metrics = _next_tick(next_metrics, self.s.metrics_period_s, now)
            if not self.ready_written and self._check_ready(now, deadline):
                self._shutdown()
                return 1
            self.rec.send_due(now)  # the setpoints of this turn are out
        self._shutdown()
        return 0

    def _drain_inbox(self, now: float) -> bool:
        """Handle queued commands; True if a stop was requested.  Of several new commands for
        one vehicle waiting together only the newest (highest ``seq``) is sent, as a radio that
        streams the latest setpoint would; the others are counted as ``superseded``.  One the
        watchdog takes as old (a duplicate, or older than the last sent) goes to it as before.
        With a command link model every command crosses the modelled link."""
        latest: dict[int, tuple[Vehicle, wire.VelocityCommand]] = {}
        if self.fast_ready:  # the datagrams first: they are the freshest commands there are
            self.fast_ready = False
            got = fastpath.recv_all(self.fast_sock)  # type: ignore[arg-type]
            self.fast_counts["batches"] += 1
            self.fast_counts["commands"] += len(got)
            for payload in got:
                self._take(None, payload, now, latest)
        while True:
            try:
                kind, agent, payload, queued_at = self.inbox.items.get_nowait()
            except queue.Empty:
                for v, cmd in latest.values():
                    self._apply(v, cmd, now)
                return False
            if kind == "stop":
                return True
            self.inbox_wait.add(time.monotonic() - queued_at)
            self._take(agent, payload, now, latest)

    def _take(
        self, agent: int | None, payload: bytes, now: float,
        latest: dict[int, tuple[Vehicle, wire.VelocityCommand]],
    ) -> None:
        """One command's payload, from agent ``agent``'s key (None: a datagram, whose command
        names its agent): checked, then kept as the newest of its vehicle, or pushed through
        the command link."""
        try:
            cmd = wire.decode(payload, wire.VelocityCommand)
        except wire.WireError as exc:
            self.counts["bad_commands"] += 1
            log.warning("agent %s: bad command dropped: %s", agent or "?", exc)
            return
        if not plausible(cmd):
            self.counts["bad_commands"] += 1
            log.warning("agent %s: implausible command dropped: %s", agent or "?", cmd)
            return
        v = self.by_agent.get(cmd.agent if agent is None else agent)
        if v is None or cmd.agent != v.agent:
            self.counts["wrong_agent"] += 1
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
            self.rec.series(now, f"{base}/vx", cmd.vx)  # 100 Hz per vehicle: buffered
            self.rec.series(now, f"{base}/vy", cmd.vy)

    def _service(self, v: Vehicle, now: float) -> None:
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
        action = v.watchdog.tick(now)
        if action is Action.HOLD:
            t.tag = None
            link.commander.send_stop_setpoint()
            self._event(v, now, "stream fresh -> holding (command stale)")
        elif action is Action.STOP:
            t.tag = None
            link.commander.send_notify_setpoint_stop()
            self._event(v, now, "stream -> stopped (no command: vehicle failsafe takes over)")
        link.keepalive(now)
        self._supervise_startup(v, now)
        self._supervise_engage(v, now)
        t.flush(now)
        due = min(link.next_wakeup(now), t.next_due())
        deadline = v.watchdog.next_deadline()
        if deadline is not None:
            due = min(due, deadline)
        if v.commands is not None:
            nxt = v.commands.next_due()
            if nxt is not None:
                due = min(due, nxt)
        if link.state is LinkState.FAILED and v.watchdog.state is not Stream.STOPPED:
            due = min(due, v.retry_at)
        v.due = due

    def _observe(self, v: Vehicle, now: float) -> None:
        link = v.link
        if link.heartbeat is not v.heartbeat:
            v.heartbeat, v.heartbeat_at = link.heartbeat, now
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

    def _supervise_startup(self, v: Vehicle, now: float) -> None:
        state = v.link.state
        if state is LinkState.FAILED:
            if not v.failed_noted:
                v.failed_noted = True
                v.startup_failures += 1
                v.failure = v.link.failure_reason
                v.retry_at = now + self.s.startup_retry_s
                self._event(v, now, f"offboard start-up failed: {v.failure}; retrying", True)
            if now >= v.retry_at and v.watchdog.state is not Stream.STOPPED:
                v.failed_noted = False
                v.link.start_offboard(now)
        elif state is LinkState.READY and not v.ready_once:
            v.ready_once = True
            v.engage_hb = v.link.heartbeat
            self._event(v, now, "offboard start-up done: armed in OFFBOARD")

    def _supervise_engage(self, v: Vehicle, now: float) -> None:
        link = v.link
        e = v.engage
        if e is None:
            if now < v.engage_retry_at or not needs_engage(
                link.state is LinkState.READY,
                v.watchdog.state,
                link.heartbeat,
                link.heartbeat is not v.engage_hb,
                False,
            ):
                return
            mode = px4_mode_name(link.heartbeat)
            self._event(v, now, f"re-engaging OFFBOARD (vehicle {mode}, armed={link.armed})")
            e = v.engage = OffboardStartup(self.s.engage_setpoints)
            e.start()
            v.engage_base = link.commander.setpoints_sent
            v.engage_seen = {cid: link.outcomes.get(cid) for cid in _ENGAGE_IDS}
        if v.watchdog.state is not Stream.FRESH:
            v.engage = None
            return
        command = e.on_setpoints(link.commander.setpoints_sent - v.engage_base)
        if command is not None:
            link.send_command(command, now)
        for cid in _ENGAGE_IDS:
            outcome = link.outcomes.get(cid)
            if outcome is not None and outcome is not v.engage_seen.get(cid):
                v.engage_seen[cid] = outcome
                command = e.on_outcome(outcome)
                if command is not None:
                    link.send_command(command, now)
        if e.state is LinkState.READY:
            v.engage, v.engage_hb = None, link.heartbeat
            v.engages += 1
            self._event(v, now, "re-engaged: OFFBOARD and armed")
        elif e.state is LinkState.FAILED:
            v.engage = None
            v.engage_failures += 1
            v.engage_retry_at = now + self.s.startup_retry_s
            self._event(v, now, f"re-engagement failed: {e.reason}", True)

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
            {"role": ROLE, "name": self.s.name, "ready": ready, "failures": failures,
             "startup_s": round(now - self.started_at, 3)},
        )
        self.ready_written = not give_up
        self.gave_up = give_up
        return give_up

    # ------------------------------------------------------------ reports

    def _status(self, v: Vehicle, now: float) -> wire.VehicleStatus:
        setpoints, acks, heartbeats = v.link.status_counts()
        link_ok = v.heard_at is not None and now - v.heard_at < LINK_OK_S
        return wire.VehicleStatus(
            agent=v.agent,
            t=now,
            armed=bool(v.link.armed),
            mode=px4_mode_name(v.link.heartbeat),
            link_ok=link_ok,
            setpoints_sent=setpoints,
            acks=acks,
            heartbeats=heartbeats,
            stream=v.watchdog.state.value,
            stream_since=v.watchdog.since,
        )

    def _publish_due_statuses(self, now: float) -> None:
        """The statuses due at ``now``: vehicle k of n is looked at every ``status_period_s``
        at phase k / n of it, so that one turn of the loop never holds the setpoints of this
        turn behind all 50 statuses.  After a stall longer than a period the round goes on
        from now, without making up the statuses missed."""
        n = len(self.vehicles)
        if not n:
            self._status_next = _INF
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

    def _publish_status(self, now: float) -> None:
        """Every vehicle's status, published (at the end of the run)."""
        for v in self.vehicles:
            self._status_of(v, now, refresh=True)

    def _status_of(self, v: Vehicle, now: float, refresh: bool) -> None:
        """Vehicle ``v``'s status: published if ``refresh`` or if what it tells the agents
        changed since the last one published (the agents act on changes only, and 50
        vehicles' statuses at 10 Hz were 1,000 Zenoh callbacks a second in the agents); every
        ``status_refresh_s`` in any case."""
        status = self._status(v, now)
        said = wire.status_says(status)
        if refresh or said != v.last_published:
            v.last_published = said
            v.refresh_at = now + self.s.status_refresh_s
            self._publish(wire.status_key(self.p, v.agent), wire.encode(status))
        report = (status.armed, status.mode, status.link_ok, v.watchdog.state)
        if report != v.last_report:
            v.last_report = report
            self._event(
                v, now,
                f"status armed={status.armed} mode={status.mode} "
                f"link_ok={status.link_ok} stream={v.watchdog.state.value}",
            )

    def metrics(self) -> dict[str, wire.MetricValue]:
        """Aggregate counters over the vehicles (<= 64 values, wire.Metrics' cap)."""
        now = self.clock()
        out: dict[str, wire.MetricValue] = {"vehicles": len(self.vehicles)}
        for state in LinkState:
            out[f"link.{state.value}"] = sum(v.link.state is state for v in self.vehicles)
        out["link_ok"] = sum(
            v.heard_at is not None and now - v.heard_at < LINK_OK_S
            for v in self.vehicles
        )
        for stream in Stream:
            out[f"stream.{stream.value}"] = sum(v.watchdog.state is stream for v in self.vehicles)
        wd = [v.watchdog.counts for v in self.vehicles]
        for name in ("accepted", "dropped_old", "holds", "stops", "resumes"):
            out[f"commands.{name}"] = sum(getattr(c, name) for c in wd)
        out.update({f"commands.{k}": n for k, n in self.counts.items() if k != "loop_iterations"})
        out["commands.inbox_dropped"] = self.inbox.dropped
        if self.fast_sock is not None:
            out["fast.commands"] = self.fast_counts["commands"]
            out["fast.batches"] = self.fast_counts["batches"]
        out["startup_failures"] = sum(v.startup_failures for v in self.vehicles)
        out["engages"] = sum(v.engages for v in self.vehicles)
        out["engage_failures"] = sum(v.engage_failures for v in self.vehicles)
        stats = [v.link.stats(now) for v in self.vehicles]
        for name in (
            "setpoints_sent", "commands_sent", "command_retries", "datagrams_received",
            "heartbeats_received", "acks_received", "telemetry_received", "bad_data",
            "send_errors", "recv_errors",
        ):
            out[f"mavlink.{name}"] = sum(int(s[name]) for s in stats)
        out["mavlink.no_peer"] = sum(v.transport.no_peer for v in self.vehicles)
        out["mavlink.delayed_send_errors"] = sum(v.transport.send_errors for v in self.vehicles)
        for name, lines in (
            ("command", [v.commands for v in self.vehicles]),
            ("mavlink_out", [v.transport.out_line for v in self.vehicles]),
            ("mavlink_in", [v.transport.in_line for v in self.vehicles]),
        ):
            counters = [ln.model.counters for ln in lines if ln is not None]
            out[f"linkmodel.{name}.sent"] = sum(c.sent for c in counters)
            out[f"linkmodel.{name}.delivered"] = sum(c.delivered for c in counters)
            out[f"linkmodel.{name}.dropped"] = sum(
                c.dropped_loss + c.dropped_burst + c.dropped_partition for c in counters
            )
        for key, value in self.latency.summary().items():
            if value is not None:
                name = key.replace("_s", "_ms")
                out[f"latency.{name}"] = value if key == "count" else round(value * 1e3, 3)
        early = self.latency_before_start
        if early.count:
            out["latency_before_start.count"] = early.count
            out["latency_before_start.max_ms"] = round(1e3 * (early.max or 0.0), 3)
        wait = self.inbox_wait
        if wait.count:
            out["inbox_wait.p99_ms"] = round(1e3 * (wait.percentile(99.0) or 0.0), 3)
            out["inbox_wait.max_ms"] = round(1e3 * (wait.max or 0.0), 3)
        out["loop_iterations"] = self.counts["loop_iterations"]
        out["cpu_percent"] = round(self._cpu_percent(), 1)
        return out

    def _record_latency(self, value: float, flying: bool) -> None:
        (self.latency if flying else self.latency_before_start).add(value)

    def _metrics_bytes(self) -> bytes:
        msg = wire.Metrics(ROLE, self.s.name, time.time(), self.metrics())
        return wire.encode(msg)

    def _cpu_percent(self) -> float:
        cpu, wall = time.process_time(), time.monotonic()
        cpu0, wall0 = self._cpu
        if wall - wall0 > 0.0:
            self.cpu_percent = 100.0 * (cpu - cpu0) / (wall - wall0)
        self._cpu = (cpu, wall)
        return self.cpu_percent

    def final_report(self) -> dict[str, Any]:
        """Aggregates plus per-vehicle detail, for ``<run-dir>/metrics/radio-<name>.json``."""
        now = self.clock()
        per_vehicle = {}
        for v in self.vehicles:
            c = v.watchdog.counts
            per_vehicle[str(v.agent)] = {
                "link": v.link.stats(now),
                "stream": v.watchdog.state.value,
                "watchdog": {"accepted": c.accepted, "dropped_old": c.dropped_old,
                             "holds": c.holds, "stops": c.stops, "resumes": c.resumes},
                "startup_failures": v.startup_failures,
                "last_failure": v.failure,
                "engages": v.engages,
                "engage_failures": v.engage_failures,
                "latency": v.latency.summary(),
                "latency_before_start": v.latency_before_start.summary(),
                "linkmodel": {
                    name: line.model.counters.as_dict()
                    for name, line in (("command", v.commands),
                                       ("mavlink_out", v.transport.out_line),
                                       ("mavlink_in", v.transport.in_line))
                    if line is not None
                },
                "status": _asdict(self._status(v, now)),
            }
        return {
            "role": ROLE,
            "name": self.s.name,
            "t": now,
            "values": self.metrics(),
            "latency": self.latency.summary(),
            "latency_before_start": self.latency_before_start.summary(),
            "inbox_wait": self.inbox_wait.summary(),
            "sched": realtime.policy(),
            "clock": {"steps": self.fleet_clock.steps,
                      "step_max_ms": round(1e3 * self.fleet_clock.step_max, 3)},
            "vehicles": per_vehicle,
        }

    def _write_final(self) -> None:
        path = self.s.run_dir / "metrics" / f"radio-{self.s.name}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.final_report(), indent=1, default=str))
        os.replace(tmp, path)

    def _event(self, v: Vehicle, now: float, text: str, warn: bool = False) -> None:
        (log.warning if warn else log.info)("t=%.3f agent %d: %s", now, v.agent, text)
        self.rec.text(now, f"radio/{self.s.name}/vehicle/{v.agent}", text)

    # ------------------------------------------------------------ stop

    def _shutdown(self) -> None:
        """LAND every vehicle that has been heard from, stop streaming, wait for the ACKs."""
        self.stopping = True
        now = self.clock()
        for v in self.vehicles:
            v.link.commander.send_notify_setpoint_stop()
            if v.heartbeat is not None:
                v.land_sent = v.link.outcomes.get(_LAND_ID)
                v.landing = True
                v.link.land(now)
                self._event(v, now, "shutdown: LAND sent, streaming stopped")
            self._service(v, now)
        deadline = now + self.s.shutdown_timeout_s
        while now < deadline:
            pending = [v for v in self.vehicles if v.landing]
            for v in pending:
                outcome = v.link.outcomes.get(_LAND_ID)
                if outcome is not v.land_sent:
                    v.landing = False
                    self._event(v, now, f"shutdown: {outcome.describe() if outcome else 'LAND'}")
            busy = any(
                v.landing or (v.transport.out_line is not None and len(v.transport.out_line))
                for v in self.vehicles
            )
            if not busy:
                break
            wake = min(deadline, min((v.due for v in self.vehicles), default=_INF))
            for key, _ in self.selector.select(max(0.0, wake - now)):
                if key.data is None:
                    self.inbox.drain_pipe()
                elif key.data is _FAST:
                    self.fast_ready = True
                else:
                    key.data.readable = True
            now = self.clock()
            if self._second_stop():
                break
            for v in self.vehicles:
                if v.readable or v.due <= now:
                    self._service(v, now)
        self._publish_status(now)
        self._write_final()

    def _second_stop(self) -> bool:
        while True:
            try:
                kind, *_ = self.inbox.items.get_nowait()
            except queue.Empty:
                return False
            if kind == "stop":
                return True

    def close(self) -> None:
        for v in self.vehicles:
            v.link.close()
        self.selector.close()
        if self.fast_sock is not None:
            self.fast_sock.close()
        self.rec.close()


def plausible(cmd: wire.VelocityCommand) -> bool:
    """Velocities within :data:`MAX_SPEED` and times within :data:`MAX_TIME` (the wire schema
    only asks for finite numbers)."""
    speeds, times = (cmd.vx, cmd.vy, cmd.vz), (cmd.t, cmd.pose_t)
    return all(abs(v) <= MAX_SPEED for v in speeds) and all(abs(t) <= MAX_TIME for t in times)


def _next_tick(previous: float, period: float, now: float) -> float:
    nxt = previous + period
    return nxt if nxt > now else now + period


def _asdict(status: wire.VehicleStatus) -> dict[str, Any]:
    return dataclasses.asdict(status)


# ================================================================ Zenoh shell


def main(conf: Any, settings: Settings) -> int:
    """Serve the radio until SIGINT or SIGTERM; returns the exit status (0, or 1 if no vehicle
    came up before the start-up deadline)."""
    realtime.apply(settings.cfg.sched.fifo_priority, f"radio {settings.name}")  # threads inherit
    import zenoh

    from deploy.base.session import direct, open_session

    zenoh.init_log_from_env_or("error")
    radio = settings.radio
    if settings.ready_file is not None:
        settings.ready_file.unlink(missing_ok=True)
    inbox = _Inbox()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        inbox.put("stop")

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    entities: list[Any] = []
    keep_ready_file = False
    try:
        with open_session(conf, settings.open_timeout_s) as session:
            p = settings.cfg.key_prefix
            publishers: dict[str, Any] = {}

            def publish(key: str, payload: bytes) -> None:
                pub = publishers.get(key)
                if pub is None:
                    pub = publishers[key] = session.declare_publisher(key)
                pub.put(payload)

            def sink(agent: int) -> Callable[[Any], None]:
                def on_sample(sample: Any) -> None:
                    inbox.put("cmd", agent, sample.payload.to_bytes())

                return on_sample

            bridge = Bridge(settings, publish, inbox)
            try:
                entities.append(
                    session.liveliness().declare_token(wire.alive_key(p, ROLE, settings.name))
                )
                entities.extend(  # direct: the hand-off to a Python thread costs 0.3-1 ms
                    session.declare_subscriber(wire.cmd_key(p, i), direct(sink(i)))
                    for i in radio.agents
                )
                log.info(
                    "radio %s: serving agents %s (%s mode, %.0f Hz)",
                    settings.name, list(radio.agents), radio.mode, radio.setpoint_rate_hz,
                )
                status = bridge.run()
                keep_ready_file = bridge.gave_up
            finally:
                _undeclare(entities)
                _undeclare(publishers.values())
                bridge.close()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        inbox.close()
        if settings.ready_file is not None and not keep_ready_file:
            settings.ready_file.unlink(missing_ok=True)
    return status


def _undeclare(entities: Iterable[Any]) -> None:
    for entity in entities:
        with contextlib.suppress(Exception):
            entity.undeclare()
