"""The agent's I/O shell: it sequences the pure core's decisions over a network that may be
late, lossy or absent, through a :class:`Transport` (Zenoh, or a fake in tests) and an optional
cloud link model.  Inputs carry mission time ``now`` [s]: a pose, a reply, a tick.  An access
(Table I) downloads the neighbour's row, runs ``core.on_access`` and uploads the new row until
it is acknowledged or superseded.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

from agent.core.agent import AgentCore, Phase
from agent.core.estimates import back_reckon, predict_position
from agent.core.membership import Ring
from agent.core.params import ControlParams
from agent.core.row import CloudRow
from agent.tracking import IntegratedPose
from deploy.base import wire
from deploy.base.linkmodel import DelayLine, LinkModel
from deploy.base.plausibility import Refusals, pose_refusal

Vec = tuple[float, float]
Commands = list[tuple[float, Vec]]  # (time sent, u) from the one in force at a pose's time

POSE_HISTORY = 128  # poses kept with the commands sent after each, for :meth:`_y_at`
POSE_INTERVAL_GAIN = 0.05  # the EWMA gain of the poses' interval (about 20 poses of memory)
_SEND = {"row": "request_row", "write": "write_row"}  # the cloud's requests, by kind


class Transport(Protocol):
    """What the shell needs from the network; answers come to :meth:`AgentShell.on_reply`."""

    def request_bearing(self, req_id: int, msg: wire.BearingRequest) -> None: ...
    def request_row(self, req_id: int, agent: int) -> None: ...
    def write_row(self, req_id: int, row: CloudRow) -> None: ...
    def publish_command(self, cmd: wire.VelocityCommand) -> None: ...
    def publish_telemetry(self, msg: wire.AgentTelemetry) -> None: ...
    def publish_event(self, msg: wire.AgentEvent) -> None: ...


@dataclass(slots=True)
class ShellCounters:
    poses: int = 0
    stale_poses: int = 0
    bearing_requests: int = 0
    bearing_timeouts: int = 0
    downloads: int = 0
    download_timeouts: int = 0
    uploads: int = 0
    upload_retries: int = 0
    upload_rejects: int = 0
    late_replies: int = 0
    copies_sent: int = 0  # extra copies of cloud requests (``request_copies``)
    duplicate_replies: int = 0  # answers to a copy after the first answer
    commands: int = 0
    bad_replies: int = 0
    pose_age_sum: float = 0.0  # Σ (arrival − capture) of poses [s]
    pose_age_max: float = 0.0
    bearings_backdated: int = 0  # measured before the latest pose: paired from the history


@dataclass(slots=True)
class _Pending:
    req_id: int
    kind: str  # "bearing" | "row" | "write"
    sent: float
    deadline: float
    row: CloudRow | None = None


@dataclass(slots=True)
class AccessRecord:
    """One completed access, for metrics: when, the round trips [s], what was decided."""

    t: float
    rtt_download: float
    beta_hat: float | None
    omega: float
    tau_next: float
    rtt_upload: float = math.nan


@dataclass(frozen=True, slots=True)
class MeasurementRecord:
    """One bearing taken, for the recording: measured at ``t`` [s] at the pose ``y`` [m] it
    was paired with, the bearing ``phi`` (unit), the estimate ``x_hat`` (9a) [m] it gave;
    ``z`` the altitude of the latest pose [m]."""

    t: float
    y: Vec
    phi: Vec
    x_hat: Vec
    z: float


@dataclass(slots=True)
class AgentShell:
    """Agent ``i``'s shell around its core.  Times in s.

    Commands go on every new pose, and every ``control_period`` when poses stop coming
    (dead-reckoned meanwhile); ``command_hold``: how long one stays in force (the pose period)
    until the poses' own interval is measured, then that interval, at most ``control_period`` (a
    vehicle's telemetry comes at its rate, not the mocap's); ``velocity_lead`` and
    ``velocity_gain``: :mod:`agent.lead`; ``integrated_pose``: the pose (8b) runs on under
    position + feed-forward and its correction added to each command (:mod:`agent.tracking`;
    None: the measured pose, no correction). Before ``start_time`` the agent only hovers.
    ``cmd_seq_start``: the first command's and request's number - 1, so that a restarted process
    continues above its predecessor's (the radio drops a command not above the last). While a
    cloud request went unanswered within ``loss_memory``, each download and upload is sent
    ``request_copies`` times (same id; the first answer counts). A pose stamped more than
    ``max_skew`` ahead of ``now`` is refused, counted in ``refusals``.
    """

    i: int
    params: ControlParams
    transport: Transport
    request_timeout: float = 0.25
    control_period: float = 0.02
    command_hold: float = 0.01
    telemetry_period: float = 0.1
    altitude: float = 1.0  # [m], held by the vertical velocity command (gain 1/s)
    velocity_lead: float = 0.0
    velocity_gain: float = 1.0
    start_time: float = -math.inf
    cloud_link: tuple[LinkModel, LinkModel] | None = None  # (request leg, reply leg)
    cmd_seq_start: int = 0
    request_copies: int = 1
    loss_memory: float = 10.0
    max_skew: float = math.inf
    integrated_pose: IntegratedPose | None = None
    core: AgentCore = field(init=False)
    refusals: Refusals = field(default_factory=Refusals)
    upload_rejects_by: Counter[str] = field(default_factory=Counter)  # the cloud's reasons
    counters: ShellCounters = field(default_factory=ShellCounters)
    accesses: list[AccessRecord] = field(default_factory=list)
    measurements: list[MeasurementRecord] = field(default_factory=list)
    _pose: Vec | None = None
    _pose_z: float = 0.0
    _pose_t: float = -math.inf
    _pose_interval: float = math.nan  # the poses' mean interval [s] (an EWMA)
    _pose_seq: int = -1
    _next_id: int = 0
    _pending: dict[int, _Pending] = field(default_factory=dict)
    _out: DelayLine[tuple[str, int, Any]] | None = None
    _in: DelayLine[tuple[int, Any]] | None = None
    _hello_done: bool = False
    _access_busy: bool = False
    _upload: _Pending | None = None
    _next_control: float = -math.inf
    _next_telemetry: float = -math.inf
    _cmd_seq: int = 0
    _u: Vec = (0.0, 0.0)
    _commands: Commands = field(default_factory=list)  # (sent, u) since the pose
    # (t, pose, the commands since it) of the poses before the latest
    _history: deque[tuple[float, Vec, Commands]] = field(
        default_factory=lambda: deque(maxlen=POSE_HISTORY)
    )
    _started: bool = False
    _fresh_for: float = math.nan  # the τ_next a bearing was asked for (params.fresh_bearing)
    _last_loss: float = -math.inf
    _answered: dict[int, None] = field(default_factory=dict)  # recent ids, for duplicates
    _neighbour_alive: bool = True  # liveliness of the neighbour's process
    _neighbour_commanded: bool = True  # its radio streams its commands (VehicleStatus.stream)

    def __post_init__(self) -> None:
        self.core = AgentCore(self.i, self.params)
        # requests too: cloud/rep/i carries only the number, so a predecessor's late reply
        # cannot be taken for an answer to this process's
        self._cmd_seq = self._next_id = self.cmd_seq_start
        if self.cloud_link is not None:
            self._out = DelayLine(self.cloud_link[0])
            self._in = DelayLine(self.cloud_link[1])

    # ---------------------------------------------------------------- inputs
    def takes_pose(self, pose: wire.Pose, now: float = math.inf) -> bool:
        """Would :meth:`on_pose` use ``pose`` (this agent's, newer than the last one used, at
        ``now`` not from the future)?"""
        fresh = pose.agent == self.i and pose.seq > self._pose_seq
        return fresh and pose.t - now <= self.max_skew

    def on_pose(self, now: float, pose: wire.Pose) -> None:
        """A mocap pose of this agent's vehicle: older or duplicate ones are dropped; a newer one
        stamped in the future is refused (counted, never taken, so it cannot make later poses
        stale)."""
        if not self.takes_pose(pose):
            self.counters.stale_poses += 1
            return
        refusal = pose_refusal(pose, now, self.max_skew)
        if refusal is not None:
            if (line := self.refusals.add(now, refusal)) is not None:
                self._event(now, "refused", line)
            return
        self._pose_seq = pose.seq
        if self._pose is not None:  # its command list is not appended to from here on
            self._history.append((self._pose_t, self._pose, self._commands))
        # the commands since this pose, from the one in force when it was taken
        keep = [k for k, (t_k, _) in enumerate(self._commands) if t_k <= pose.t]
        self._commands = self._commands[keep[-1] if keep else 0 :] or [(pose.t, self._u)]
        self._pose = (pose.x, pose.y)
        self.core.on_pose(pose.t, self._pose)
        self._pose_z = pose.z
        self._measure_interval(pose.t - self._pose_t)
        self._pose_t = pose.t
        self.counters.poses += 1
        age = now - pose.t
        self.counters.pose_age_sum += age
        self.counters.pose_age_max = max(self.counters.pose_age_max, age)
        if now < self.start_time:
            return
        if not self._started:
            self._started = True
            self._event(now, "start", f"first pose at ({pose.x:.3f}, {pose.y:.3f})")
        if self.core.phase is Phase.UNMEASURED or self.core.measurement_due(self._y(now)):
            self._request_bearing(now)
        if self._hello_done:
            self._control(now, fresh_pose=True)

    def on_reply(self, now: float, req_id: int, msg: Any) -> None:
        """An answer to request ``req_id`` (``None``: an error reply), a cloud reply through the
        reply leg of the link model."""
        pend = self._pending.get(req_id)
        if self._in is None or (pend is not None and pend.kind == "bearing"):
            self._handle_reply(now, req_id, msg)
        else:
            self._in.push(now, (req_id, msg))

    def on_neighbour(self, now: float, alive: bool) -> None:
        """The neighbour's process left or came back (liveliness); the core re-plans."""
        self._neighbour_present(now, alive=alive, commanded=self._neighbour_commanded)

    def on_ring(self, now: float, ring: Ring) -> None:
        """The cloud's ring (pushed, asked for, or carried by a reply): a newer one goes to the
        core (``on_membership``); with a new neighbour, nothing heard of the old one counts."""
        if ring.version <= self.core.ring.version:
            return
        j = self.core.j
        self.core.on_membership(now, ring)
        if self.core.j != j:
            self._neighbour_alive = self._neighbour_commanded = True
        where = f"neighbour {self.core.j}" if self.i in ring else "off the ring"
        self._event(now, "ring", f"version {ring.version}: members {list(ring.members)}; {where}")

    def on_neighbour_vehicle(self, now: float, status: wire.VehicleStatus) -> None:
        """A status of the neighbour's vehicle: while its commands do not reach its radio it is
        taken as gone (alive but cut off, its row cannot say that it stands still)."""
        if status.stream == "waiting":
            return  # its radio has had no command since it started: nothing to go by
        commanded = status.stream == "fresh"
        if commanded != self._neighbour_commanded:
            kind = "neighbour_follows" if commanded else "neighbour_held"
            self._event(now, kind, f"agent {status.agent}: stream {status.stream}")
        # held since stream_since: it stands where its row puts it then
        stopped_at = None if commanded else min(status.stream_since, now)
        self._neighbour_present(now, self._neighbour_alive, commanded, stopped_at)

    def _neighbour_present(
        self, now: float, alive: bool, commanded: bool, stopped_at: float | None = None
    ) -> None:
        was = self._neighbour_alive and self._neighbour_commanded
        self._neighbour_alive, self._neighbour_commanded = alive, commanded
        if (alive and commanded) != was:
            self.core.on_neighbour(now, alive and commanded, stopped_at)

    def on_vehicle(self, now: float, status: wire.VehicleStatus) -> None:
        """A status of this agent's vehicle: does it follow the commands?"""
        commanded = status.stream in ("fresh", "waiting")
        following = status.link_ok and status.armed and status.mode == "OFFBOARD" and commanded
        was_held = self.core.vehicle_held
        self.core.on_vehicle(now, following)
        if self.core.vehicle_held != was_held:
            self._event(now, "vehicle_follows" if following else "vehicle_held", status.mode)

    def tick(self, now: float) -> None:
        """Release due messages, time out lost requests, run due accesses and outputs."""
        if self._out is not None:
            for kind, req_id, payload in self._out.pop_due(now):
                self._send(kind, req_id, payload)
        if self._in is not None:
            for req_id, msg in self._in.pop_due(now):
                self._handle_reply(now, req_id, msg)
        self._expire(now)
        if not self._flying(now):
            self._control(now, zero=True)
            return
        if not self._hello_done:  # nothing was asked of the cloud before this first row
            self._write(now, self.core.initial_row(now, self._y(now)))
            self._hello_done = True
        if not self._access_busy and now >= self.core.tau_next:
            self._access(now)
        self._control(now)
        self._telemetry(now)

    @property
    def j(self) -> int:
        """The neighbour whose row the agent downloads (it follows the ring)."""
        return self.core.j

    @property
    def cloud_busy(self) -> bool:
        """Whether a cloud access (its download or its upload) waits for an answer."""
        return self._access_busy or self._upload is not None

    def _flying(self, now: float) -> bool:
        """From t = 0, with a pose, once measured; until then only zero commands go out."""
        return not (
            now < self.start_time or self._pose is None or self.core.phase is Phase.UNMEASURED
        )

    def next_wakeup(self, now: float) -> float:
        """The next time :meth:`tick` has work (of what it serves at ``now`` only)."""
        times = [self._next_control]
        if self._flying(now):  # telemetry rides on a pose's turn unless none came in time
            times.append(self._next_telemetry + 1.5 * self.command_hold)
        if now < self.start_time:
            times.append(self.start_time)
        if self._hello_done and not self._access_busy and not self._awaiting_fresh_bearing():
            times.append(self.core.tau_next)
        times.extend(p.deadline for p in self._pending.values())
        for line in (self._out, self._in):
            if line is not None and (d := line.next_due()) is not None:
                times.append(d)
        return max(now, min(times))

    def _y(self, t: float) -> Vec:
        """The position [m] at mission time t, dead-reckoned from the latest pose."""
        assert self._pose is not None
        return predict_position(self._pose, self._pose_t, self._commands, t)

    def _y_at(self, t: float) -> Vec:
        """The position at the past instant t of a bearing (9a) measured before the latest
        pose: reckoned from the nearer of the two poses around t (forward from the one before,
        backward from the one after, which counts after a gap in the stream); older than the
        history, the oldest pose kept."""
        if t >= self._pose_t or not self._history:
            return self._y(t)
        self.counters.bearings_backdated += 1
        assert self._pose is not None
        t_b, y_b = self._pose_t, self._pose  # the pose just after t
        for t_a, y_a, commands in reversed(self._history):
            if t_a <= t:
                if t_b - t < t - t_a:  # (the commands sent after t_a cover t .. t_b)
                    return back_reckon(y_b, t_b, commands, t)
                return predict_position(y_a, t_a, commands, t)
            t_b, y_b = t_a, y_a
        return self._history[0][1]

    # ---------------------------------------------------------------- requests
    def _new_request(self, now: float, kind: str, **kw: Any) -> _Pending:
        self._next_id += 1
        pend = _Pending(self._next_id, kind, now, now + self.request_timeout, **kw)
        self._pending[pend.req_id] = pend
        return pend

    def _queue(self, now: float, kind: str, req_id: int, payload: Any) -> None:
        """A cloud request, through the request leg of the link model if any, in
        ``request_copies`` copies while a loss is recent."""
        copies = self.request_copies if now - self._last_loss < self.loss_memory else 1
        self.counters.copies_sent += copies - 1
        for _ in range(copies):
            if self._out is None:
                self._send(kind, req_id, payload)
            else:
                self._out.push(now, (kind, req_id, payload))

    def _send(self, kind: str, req_id: int, payload: Any) -> None:
        getattr(self.transport, _SEND[kind])(req_id, payload)

    def _request_bearing(self, now: float) -> None:
        if self._bearing_pending():
            return
        pend = self._new_request(now, "bearing")
        self.counters.bearing_requests += 1
        self.transport.request_bearing(pend.req_id, wire.BearingRequest(self.i, now))

    def _access(self, now: float) -> None:
        """The download due at τ_next, after a fresh bearing with ``params.fresh_bearing``."""
        tau = self.core.tau_next
        if self.core.bearing_due_before_access(tau):
            if self._fresh_for != tau:
                self._fresh_for = tau
                self._request_bearing(now)  # (or the one already on its way)
                return
            if self._awaiting_fresh_bearing():
                return
        self._download(now)

    def _awaiting_fresh_bearing(self) -> bool:
        return self._fresh_for == self.core.tau_next and self._bearing_pending()

    def _bearing_pending(self) -> bool:
        return any(p.kind == "bearing" for p in self._pending.values())

    def _download(self, now: float) -> None:
        pend = self._new_request(now, "row")
        self._access_busy = True
        self.counters.downloads += 1
        self._queue(now, "row", pend.req_id, self.core.j)

    def _write(self, now: float, row: CloudRow, retry: bool = False) -> None:
        if self._upload is not None and self._upload.req_id in self._pending:
            del self._pending[self._upload.req_id]  # superseded
        pend = self._new_request(now, "write", row=row)
        self._upload = pend
        self.counters.uploads += 1
        self.counters.upload_retries += retry
        self._queue(now, "write", pend.req_id, row)

    def _expire(self, now: float) -> None:
        for pend in [p for p in self._pending.values() if p.deadline <= now]:
            del self._pending[pend.req_id]
            if pend.kind == "bearing":
                self.counters.bearing_timeouts += 1
                self._event(now, "timeout", "bearing")
            elif pend.kind == "row":
                self._last_loss = now
                self.counters.download_timeouts += 1
                self._access_busy = False
                nxt = self.core.on_access_timeout(now)
                self._event(now, "timeout", f"cloud download; next attempt at {nxt:.3f}")
            elif pend.row is not None and self._upload is pend:
                self._last_loss = now
                self._event(now, "timeout", "cloud upload; re-sending")
                self._write(now, pend.row, retry=True)

    # ---------------------------------------------------------------- replies
    def _handle_reply(self, now: float, req_id: int, msg: Any) -> None:
        pend = self._pending.pop(req_id, None)
        if pend is None:
            if req_id in self._answered:
                self.counters.duplicate_replies += 1
            else:
                self.counters.late_replies += 1
            return
        self._answered[req_id] = None
        if len(self._answered) > 64:
            del self._answered[next(iter(self._answered))]
        handlers = {"bearing": self._on_bearing, "row": self._on_row, "write": self._on_ack}
        handlers[pend.kind](now, pend, msg)

    def _on_bearing(self, now: float, pend: _Pending, msg: Any) -> None:
        """A bearing: x̂ by (9a) with the pose of the instant it was measured."""
        if not isinstance(msg, wire.Bearing):
            self.counters.bad_replies += 1
            return
        y, phi = self._y_at(msg.t), (msg.phi_x, msg.phi_y)
        t_next = self.core.on_measurement(now, y, phi)
        record = MeasurementRecord(msg.t, y, phi, self.core.x_hat, self._pose_z)
        self.measurements.append(record)
        after = 1e3 * (msg.t - self._pose_t)
        detail = f"bearing at t = {msg.t:.3f}, {after:+.0f} ms after the latest pose"
        self._event(now, "measurement", f"next predicted at {t_next:.3f}; {detail}")

    def _on_row(self, now: float, pend: _Pending, msg: Any) -> None:
        """The neighbour's row (or none yet): the access (12), (8a), then the upload."""
        self._access_busy = False
        if isinstance(msg, CloudRow):
            row: CloudRow | None = msg
        elif isinstance(msg, wire.NoRow):
            row = None
        else:
            self.counters.bad_replies += 1
            self.core.on_access_timeout(now)
            return
        assert self._pose is not None
        out = self.core.on_access(now, self._y(now), row)
        self.accesses.append(
            AccessRecord(now, now - pend.sent, out.beta_hat, out.omega, out.tau_next)
        )
        self._write(now, out.upload)
        bh = "none" if out.beta_hat is None else f"{out.beta_hat:.4f}"
        detail = f"beta_hat={bh} omega={out.omega:.4f} tau_next={out.tau_next:.3f}"
        self._event(now, "access", detail + (" overtaken" if out.overtaken else ""))

    def _on_ack(self, now: float, pend: _Pending, msg: Any) -> None:
        """The cloud's answer to an upload: done, refused (counted), or junk (re-sent)."""
        if not isinstance(msg, wire.WriteAck):
            self.counters.bad_replies += 1
            if self._upload is pend and pend.row is not None:
                self._write(now, pend.row, retry=True)
            return
        if self._upload is pend:
            self._upload = None
        if not msg.accepted:
            self.counters.upload_rejects += 1
            self.upload_rejects_by[msg.reason] += 1
            self._event(now, "write_rejected", msg.reason)
        elif self.accesses and math.isnan(self.accesses[-1].rtt_upload):
            self.accesses[-1].rtt_upload = now - pend.sent

    def _measure_interval(self, dt: float) -> None:
        """One more interval [s] between two poses taken, into their mean (a gap longer than
        four control periods is an outage, not the rate)."""
        if not 0.0 < dt <= 4.0 * self.control_period:
            return
        mean = self._pose_interval
        self._pose_interval = dt if math.isnan(mean) else mean + POSE_INTERVAL_GAIN * (dt - mean)

    def _hold(self) -> float:
        """How long the next command stays in force [s]: until the next pose or the control
        timer, whichever comes first."""
        if math.isnan(self._pose_interval):
            return self.command_hold
        return min(self._pose_interval, self.control_period)

    # ---------------------------------------------------------------- outputs
    def _control(self, now: float, zero: bool = False, fresh_pose: bool = False) -> None:
        if now < self._next_control and not fresh_pose:
            return
        self._next_control = now + self.control_period
        track = self.integrated_pose
        if zero or self._pose is None:
            vx = vy = 0.0
            if track is not None:
                track.reset()
        else:
            y, hold, (cx, cy) = self._y(now), self._hold(), (0.0, 0.0)
            if track is not None:
                y = track.at(now, y)
                track.hold(self.core.velocity(y, hold))
                cx, cy = track.correction()  # outside (8b): the vehicle's tracking error
            vx, vy = self.core.velocity(y, hold, self.velocity_lead)  # (8b)
            vx, vy = self.velocity_gain * vx + cx, self.velocity_gain * vy + cy
        vz = self.altitude - self._pose_z if self._pose else 0.0
        self._u = (vx, vy)
        if len(self._commands) < 64:  # ≥ 0.64 s of commands: more than dead reckoning uses
            self._commands.append((now, self._u))
        else:  # no pose for long: keep the early ones, and the latest last
            self._commands[-1] = (now, self._u)
        self._cmd_seq += 1
        self.counters.commands += 1
        pose_t = self._pose_t if math.isfinite(self._pose_t) else now
        self.transport.publish_command(
            wire.VelocityCommand(self.i, now, vx, vy, vz, self._cmd_seq, pose_t)
        )

    def _telemetry(self, now: float) -> None:
        if now < self._next_telemetry:
            return
        self._next_telemetry = max(self._next_telemetry + self.telemetry_period, now)
        c = self.core
        beta = c.beta_hat if math.isfinite(c.beta_hat) else 0.0
        t_meas = c.next_measurement_time()
        t_meas = t_meas if math.isfinite(t_meas) else -1.0
        counts = (c.counters.accesses, c.counters.measurements)
        msg = wire.AgentTelemetry(self.i, now, *c.x_hat, beta, c.omega, c.tau_next, t_meas, *counts)
        self.transport.publish_telemetry(msg)

    def _event(self, now: float, kind: str, detail: str) -> None:
        self.transport.publish_event(wire.AgentEvent(self.i, now, kind, detail[:200]))

    def metrics(self) -> dict[str, Any]:
        rtts = [a.rtt_download + a.rtt_upload for a in self.accesses]
        rtt = sorted(r for r in rtts if math.isfinite(r))

        def pct(q: float) -> float:
            return rtt[min(len(rtt) - 1, int(q * len(rtt)))] if rtt else math.nan

        out: dict[str, Any] = {
            "agent": self.i,
            "core": asdict(self.core.counters),
            "shell": asdict(self.counters),
            "access_rtt_p50_s": pct(0.5),
            "access_rtt_p99_s": pct(0.99),
            "pose_noise_std_m": self.core.pose_noise.std,  # learnt from the poses (C5')
            "refused": self.refusals.as_dict(),  # inputs refused as implausible, by reason
            "upload_rejects_by": dict(self.upload_rejects_by),  # uploads the cloud refused
            "access_times": [a.t for a in self.accesses],
            # download + acknowledged upload [s] (None: not acknowledged), pooled by the bench
            "access_rtts_s": [round(r, 7) if math.isfinite(r) else None for r in rtts],
        }
        if self.cloud_link is not None:
            out["link_cloud"] = {
                "request": self.cloud_link[0].counters.as_dict(),
                "reply": self.cloud_link[1].counters.as_dict(),
            }
        return out
