"""The agent process: one OS process per agent, :class:`agent.shell.AgentShell` on Zenoh.

Zenoh's callbacks only enqueue into an :class:`deploy.base.inbox.Inbox`; :meth:`AgentProcess.run`
waits for an input or the shell's next wake-up, hands every input waiting to its handler (newest
pose first) and ticks the shell once.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agent import lead
from agent.clock_sync import ClockEstimate, ClockSample, ClockTracker, estimate
from agent.core.row import CloudRow
from agent.shell import AgentShell
from agent.tracking import IntegratedPose
from deploy.base import wire
from deploy.base.config import DeployConfig
from deploy.base.inbox import Inbox, Item
from deploy.base.linkmodel import LinkModel
from deploy.base.qos import declare_publisher
from deploy.base.recording import Recording, record_access, record_measurement
from deploy.base.session import (
    GcPauses,
    MissionClock,
    cloud_link_config,
    control_params,
    direct,
    on_stop_signals,
    open_session,
    write_json,
    write_ready,
)

MAX_BATCH = 256  # inputs taken off the inbox per turn of the loop at most
MAX_WAIT_S = 0.05  # longest wait of the loop [s]: inputs enqueued without a wake-up wait no longer
# the kinds of input in the agent's inbox ("bad": a pose that did not decode)
INPUTS = ("pose", "status", "neighbour_status", "alive", "reply", "bearing", "clock", "ring", "bad")
CLOCK_QUERY_S = 0.5  # timeout of one round trip to the world's clock [s]
RING_QUERY_S = 2.0  # timeout of the get of the cloud's ring at start [s]


class ZenohTransport:
    """:class:`agent.shell.Transport` on Zenoh; answers to queries come back through ``inbox``
    as ``("bearing", (req_id, reply))`` and ``("clock", (sent, reply))``.  ``channel``: the
    access channel's session (the cloud's direct link, or ``session``)."""

    def __init__(self, session: Any, channel: Any, cfg: DeployConfig, i: int, inbox: Inbox) -> None:
        p, qos = cfg.key_prefix, cfg.zenoh.qos
        self.s, self.p, self.i, self.inbox = session, p, i, inbox
        self.timeout = cfg.cloud.request_timeout_s
        self.cmd = declare_publisher(session, wire.cmd_key(p, i), "command", qos)
        self.req = declare_publisher(channel, wire.request_key(p, i), "access", qos)
        self.tel = session.declare_publisher(wire.telemetry_key(p, i))
        self.evt = session.declare_publisher(wire.event_key(p, i))

    def _ask(self, key: str, kind: str, tag: Any, wake: bool = True, **kw: Any) -> None:
        put = self.inbox.put
        self.s.get(key, direct(lambda reply: put(kind, (tag, reply), wake)), **kw)

    def request_bearing(self, req_id: int, msg: wire.BearingRequest) -> None:
        key, timeout = wire.bearing_key(self.p, self.i), 2 * self.timeout
        self._ask(key, "bearing", req_id, payload=wire.encode(msg), timeout=timeout)

    def request_clock(self, sent: float) -> None:
        key = wire.clock_key(self.p, self.i)
        self._ask(key, "clock", sent, wake=False, timeout=CLOCK_QUERY_S)

    def request_row(self, req_id: int, agent: int) -> None:
        self.req.put(wire.encode(wire.RowRequest(req_id, agent)))

    def write_row(self, req_id: int, row: CloudRow) -> None:
        self.req.put(wire.encode(wire.RowUpload(req_id, row)))

    def publish_command(self, cmd: wire.VelocityCommand) -> None:
        self.cmd.put(wire.encode(cmd))

    def publish_telemetry(self, msg: wire.AgentTelemetry) -> None:
        self.tel.put(wire.encode(msg))

    def publish_event(self, msg: wire.AgentEvent) -> None:
        self.evt.put(wire.encode(msg))

    def undeclare(self) -> None:
        for pub in (self.cmd, self.req, self.tel, self.evt):
            with contextlib.suppress(Exception):
                pub.undeclare()


@dataclass(frozen=True, slots=True)
class AgentSettings:
    """Agent ``i``'s process: the mission's epoch [s since 1970], an offset [s] added to its
    clock (fault tests)."""

    i: int
    run_dir: Path
    ready_file: Path | None
    epoch: float
    clock_offset: float = 0.0
    recording_id: str | None = None
    open_timeout: float = 10.0


def _links(cfg: DeployConfig, name: str, i: int) -> tuple[LinkModel, LinkModel] | None:
    model, rng = getattr(cfg.links, name).model(), cfg.links.rng
    if model.is_perfect:
        return None
    return LinkModel(model, rng(name, i, 0)), LinkModel(model, rng(name, i, 1))


def new_shell(cfg: DeployConfig, i: int, transport: Any, cmd_seq_start: int = 0) -> AgentShell:
    """Agent ``i``'s shell as the config describes it (of the link models the cloud's only)."""
    return AgentShell(
        i,
        control_params(cfg),
        transport,
        request_timeout=cfg.cloud.request_timeout_s,
        control_period=1.0 / cfg.rates.control_hz,
        command_hold=cfg.rates.agent_pose_period,
        telemetry_period=1.0 / cfg.rates.telemetry_hz,
        altitude=cfg.vehicles.altitude_m,
        velocity_lead=lead.command_lead(cfg, i),
        velocity_gain=lead.command_gain(cfg, i),
        start_time=0.0,
        cloud_link=_links(cfg, "cloud", i),
        cmd_seq_start=cmd_seq_start,
        request_copies=cfg.cloud.request_copies,
        loss_memory=cfg.cloud.loss_memory_s,
        max_skew=cfg.plausibility.max_skew_s,
        integrated_pose=integrated_pose(cfg, i),
    )


def integrated_pose(cfg: DeployConfig, i: int) -> IntegratedPose | None:
    """Agent ``i``'s :class:`agent.tracking.IntegratedPose`: under position + feed-forward
    setpoints with ``vehicles.integrated_pose_s`` > 0 (its correction's time:
    ``vehicles.tracking_integral_s``), else None (the measured pose)."""
    v = cfg.vehicles
    if cfg.setpoint_mode(i) != "position_velocity" or v.integrated_pose_s == 0.0:
        return None
    return IntegratedPose(v.integrated_pose_s, v.integrated_pose_max_m, v.tracking_integral_s)


def clock_reading(reply: Any) -> float | None:
    """The world's mission time in a reply of its clock (None: an error or junk)."""
    msg = _answer(reply, wire.ClockReading)
    return None if msg is None else float(msg.t)


def sync_clock(
    session: Any,
    p: str,
    i: int,
    clock: Any,
    cfg: DeployConfig,
    budget_s: float = 3.0,
    keep: list[ClockSample] | None = None,
) -> ClockEstimate | None:
    """The offset of the fastest of ``cfg.clock.samples`` round trips to the world's clock
    within ``budget_s`` [s] (None: none fast enough); ``keep`` collects the round trips."""
    samples: list[ClockSample] = [] if keep is None else keep
    deadline = time.monotonic() + budget_s
    key = wire.clock_key(p, i)
    while len(samples) < cfg.clock.samples and time.monotonic() < deadline:
        sent = clock.now()
        replies = list(session.get(key, timeout=CLOCK_QUERY_S))
        received = clock.now()
        if not replies:
            time.sleep(0.05)  # no world yet
        elif (server := clock_reading(replies[0])) is not None:
            samples.append(ClockSample(sent, server, received))
    return estimate(samples, cfg.clock.max_rtt_s)


class TrackedClock:
    """Mission time: the ``local`` clock plus the offset its :class:`ClockTracker` slews."""

    def __init__(self, local: Any, tracker: ClockTracker) -> None:
        self.local, self.tracker = local, tracker

    def now(self) -> float:
        t = self.local.now()
        return t + self.tracker.offset(t)


def synced_clock(
    session: Any, cfg: DeployConfig, st: AgentSettings
) -> tuple[Any, ClockEstimate | None, TrackedClock | None]:
    """The mission clock, the start-up estimate and (``clock.resync_s``) the tracked clock."""
    clock = MissionClock(st.epoch, st.clock_offset)
    if not cfg.clock.sync:
        return clock, None, None
    trips: list[ClockSample] = []
    synced = sync_clock(session, cfg.key_prefix, st.i, clock, cfg, keep=trips)
    tracked = None
    if cfg.clock.resync_s > 0:
        tracker = ClockTracker(synced, trips, cfg.clock.max_rtt_s, cfg.clock.slew_rate)
        tracked = TrackedClock(clock, tracker)
    if synced is None:
        later = " until a round trip in flight is faster (clock.resync_s)" if tracked else ""
        print(
            f"agent {st.i}: warning: no round trip to the world's clock within "
            f"clock.max_rtt_s = {cfg.clock.max_rtt_s} s; running on the local clock{later}",
            file=sys.stderr,
        )
    elif tracked is None:
        clock = MissionClock(st.epoch, st.clock_offset + synced.offset)
    return (clock if tracked is None else tracked), synced, tracked


def coalesce_poses(batch: list[Item], takes: Callable[[wire.Pose], bool]) -> tuple[list[Item], int]:
    """``batch`` (``(kind, msg, arrived)``, poses decoded) with only the newest of the poses
    the shell ``takes``, put first, and how many were left out; the rest keeps its order."""
    usable = [item for item in batch if item[0] == "pose" and takes(item[1])]
    if len(usable) <= 1:
        return batch, 0
    newest = max(usable, key=lambda item: item[1].seq)
    usable_ids = {id(item) for item in usable}
    rest = [item for item in batch if id(item) not in usable_ids]
    return [newest, *rest], len(usable) - 1


class StatusFilter:
    """Passes a vehicle's status on only when :func:`deploy.base.wire.status_says` something
    new; a repeat is counted."""

    def __init__(self) -> None:
        self.last: tuple[Any, ...] | None = None
        self.unchanged = 0

    def news(self, status: wire.VehicleStatus) -> bool:
        key = wire.status_says(status)
        if key == self.last:
            self.unchanged += 1
            return False
        self.last = key
        return True


def _decode(sample: Any, cls: type) -> Any:
    """The message of type ``cls`` in a Zenoh sample (None: junk)."""
    try:
        return wire.decode(sample.payload.to_bytes(), cls)
    except wire.WireError:
        return None


def _answer(reply: Any, cls: type) -> Any:
    """The message of type ``cls`` in a query's reply (None: an error reply or junk)."""
    ok = getattr(reply, "ok", None)
    return None if ok is None else _decode(ok, cls)


class AgentProcess:
    """Agent ``i``'s process around its shell: a handler ``on_<kind>(now, item, arrived)`` per
    kind of input (:data:`INPUTS`) and one loop, :meth:`run`, until the inbox is stopped.
    ``clock``: mission time [s]; ``tracked``: the same clock when it is kept up to date."""

    def __init__(
        self,
        cfg: DeployConfig,
        shell: AgentShell,
        transport: Any,
        inbox: Inbox,
        clock: Any,
        rec: Recording,
        tracked: TrackedClock | None = None,
    ) -> None:
        import zenoh

        self.p, self.i, self.j = cfg.key_prefix, shell.i, shell.j
        self.watch: NeighbourWatch | None = None  # the subscriptions on j (follows the ring)
        self.shell, self.transport, self.inbox = shell, transport, inbox
        self.clock, self.rec, self.tracked = clock, rec, tracked
        self.resync_s = cfg.clock.resync_s
        self._next_resync = time.monotonic() + self.resync_s
        self._put_kind = zenoh.SampleKind.PUT
        self.filters = {"status": StatusFilter(), "neighbour_status": StatusFilter()}
        self.bad_inputs = self.bad_replies = self.superseded = 0
        self.reply_waits: list[float] = []  # enqueue -> handled of each cloud reply [s]
        self._last_status: tuple[bool, str, bool] | None = None
        self._recorded = self._measured = 0  # accesses, measurements handed to the recording
        self.d_star, self.z_x = cfg.fleet.d_star, cfg.target.z  # [m]; x̂ at the target's altitude
        self.handlers: dict[str, Callable[[float, Any, float], None]] = {
            kind: getattr(self, f"on_{kind}") for kind in INPUTS
        }

    def run(self) -> None:
        """Serve until a stop is requested: wait, take every input waiting, one tick."""
        inbox, shell = self.inbox, self.shell
        while True:
            now = self.clock.now()
            inbox.wait(min(max(shell.next_wakeup(now) - now, 0.0), MAX_WAIT_S))
            if inbox.stop:
                return
            batch = inbox.drain(MAX_BATCH)
            self._resync()
            now = self.clock.now()
            self.serve(batch, now)
            shell.tick(now)
            if shell.j != self.j:
                self.follow(shell.j)
            if self.rec.enabled:
                self._record(now)

    def serve(self, batch: list[Item], now: float) -> None:
        """Every input of ``batch`` to its handler, of its usable poses only the newest."""
        for k, (kind, item, arrived) in enumerate(batch):
            if kind == "pose":  # decoded in place: the coalescing reads their seq
                pose = _decode(item, wire.Pose)
                batch[k] = ("pose", pose, arrived) if pose is not None else ("bad", None, arrived)
        if len(batch) > 1:
            batch, skipped = coalesce_poses(batch, lambda pose: self.shell.takes_pose(pose, now))
            self.superseded += skipped
        handlers = self.handlers
        for kind, item, arrived in batch:
            handlers[kind](now, item, arrived)

    # ------------------------------------------------------------ handlers
    def on_pose(self, now: float, pose: wire.Pose, arrived: float) -> None:
        shell = self.shell
        shell.on_pose(now, pose)
        if self.rec.enabled and shell.counters.poses % 10 == 0:
            self.rec.point(now, f"agents/{self.i}/position", (pose.x, pose.y, pose.z))

    def _status(self, kind: str, agent: int, sample: Any) -> wire.VehicleStatus | None:
        status = _decode(sample, wire.VehicleStatus)
        if status is None or status.agent != agent:
            self.bad_inputs += 1
            return None
        return status if self.filters[kind].news(status) else None

    def on_status(self, now: float, sample: Any, arrived: float) -> None:
        """This agent's vehicle's status; an event when armed, mode or link change."""
        status = self._status("status", self.i, sample)
        if status is None:
            return
        self.shell.on_vehicle(now, status)
        key = (status.armed, status.mode, status.link_ok)
        if key != self._last_status:
            self._last_status = key
            self._event(now, "vehicle", "armed={} mode={} link={}".format(*key))

    def on_neighbour_status(self, now: float, sample: Any, arrived: float) -> None:
        status = self._status("neighbour_status", self.j, sample)
        if status is not None:
            self.shell.on_neighbour_vehicle(now, status)

    def follow(self, j: int) -> None:
        """Agent ``j`` is the neighbour now (the ring changed): watch its liveliness and its
        vehicle's status instead of the old one's."""
        self.j = j
        self.filters["neighbour_status"] = StatusFilter()
        if self.watch is not None:
            self.watch.follow(j)

    def on_ring(self, now: float, sample: Any, arrived: float) -> None:
        """The cloud's ring, pushed on ``ring`` or the answer to the get at start."""
        msg = _decode(sample, wire.RingState)
        if msg is None:
            self.bad_inputs += 1
            return
        self.shell.on_ring(now, wire.ring_of(msg))

    def on_alive(self, now: float, sample: Any, arrived: float) -> None:
        """The neighbour's liveliness token appeared or went (a token of the neighbour before
        the ring changed, still in the inbox, is ignored)."""
        if str(sample.key_expr) != wire.alive_key(self.p, "agent", str(self.j)):
            return
        alive = sample.kind == self._put_kind
        self.shell.on_neighbour(now, alive)
        self._event(now, "neighbour_joined" if alive else "neighbour_left", f"agent {self.j}")

    def on_reply(self, now: float, sample: Any, arrived: float) -> None:
        """A ``CloudReply`` on the access channel; a refusal reaches the shell as None."""
        reply = _decode(sample, wire.CloudReply)
        if reply is None:
            self.bad_replies += 1
            return
        if reply.ring is not None:  # the ring the cloud answered under, first
            self.shell.on_ring(now, wire.ring_of(reply.ring))
        body = None if isinstance(reply.body, wire.ErrorReply) else reply.body
        self.shell.on_reply(now, reply.req, body)
        self.reply_waits.append(time.perf_counter() - arrived)

    def on_bearing(self, now: float, item: tuple[int, Any], arrived: float) -> None:
        req_id, reply = item
        self.shell.on_reply(now, req_id, _answer(reply, wire.Bearing))

    def on_clock(self, now: float, item: tuple[float, Any], arrived: float) -> None:
        """A round trip to the world's clock, received when it was enqueued."""
        sent, reply = item
        server = clock_reading(reply)
        if self.tracked is None or server is None:  # this round trip does not count
            return
        received = self.tracked.local.now() - (time.perf_counter() - arrived)
        self.tracked.tracker.add(ClockSample(sent, server, received))

    def on_bad(self, now: float, item: Any, arrived: float) -> None:
        self.bad_inputs += 1

    def _event(self, now: float, kind: str, detail: str) -> None:
        self.transport.publish_event(wire.AgentEvent(self.i, now, kind, detail))

    def _resync(self) -> None:
        """One round trip in flight to the world's clock every ``clock.resync_s``."""
        if self.tracked is None or (mono := time.monotonic()) < self._next_resync:
            return
        self._next_resync = mono + self.resync_s
        self.transport.request_clock(self.tracked.local.now())

    def _record(self, now: float) -> None:
        """Each new access and measurement to the recording once (entity paths:
        :mod:`deploy.base.recording`); the buffer goes out with no access on its way."""
        rec, i = self.rec, self.i
        accesses = self.shell.accesses
        for a in accesses[self._recorded :]:
            record_access(rec, i, a.t, a.omega, a.beta_hat, a.tau_next)
        self._recorded = len(accesses)
        measurements = self.shell.measurements
        for m in measurements[self._measured :]:
            record_measurement(rec, i, m.t, (*m.y, m.z), m.phi, m.x_hat, self.d_star, self.z_x)
        self._measured = len(measurements)
        if not self.shell.cloud_busy:
            rec.send_due(now, at_most=1)  # one stream a turn, after the turn's command

    def metrics(self, synced: ClockEstimate | None) -> dict[str, Any]:
        """The shell's metrics and the process's counters and clock."""
        out = self.shell.metrics()
        out.update(
            bad_inputs=self.bad_inputs,
            undecodable_replies=self.bad_replies,
            poses_superseded=self.superseded,
            inbox_dropped=self.inbox.dropped,
            reply_wait_ms=_summary_ms(self.reply_waits),
            statuses_unchanged={k: f.unchanged for k, f in self.filters.items()},
        )
        out["clock"] = clock = {
            "synced": synced is not None,
            "offset_s": synced.offset if synced else 0.0,
            "error_bound_s": synced.error_bound if synced else None,
            "samples": synced.samples if synced else 0,
        }
        if self.tracked is not None:  # in flight (clock.resync_s): where the offset ended
            tr = self.tracked.tracker
            bound = tr.error_bound if math.isfinite(tr.error_bound) else None
            clock["tracked"] = {
                "round_trips": tr.accepted,
                "untrusted": tr.rejected,
                "offset_s": tr.offset(self.tracked.local.now()),
                "error_bound_s": bound,
                "slewed_s": tr.slewed,
            }
        return out


def _summary_ms(values: list[float]) -> dict[str, float | None]:
    """p50, p99 and max of ``values`` [s], in ms (None without values)."""
    v = sorted(values)
    at = {"p50": v[len(v) // 2], "p99": v[int(0.99 * (len(v) - 1))], "max": v[-1]} if v else {}
    return {k: round(1e3 * at[k], 3) if v else None for k in ("p50", "p99", "max")}


def _access_session(
    stack: contextlib.ExitStack, st: AgentSettings, at: Sequence[str], sec: tuple[Path, str] | None
) -> Any:
    """A session on the cloud's direct link ``at`` (None without one: through the router)."""
    import zenoh

    try:
        return stack.enter_context(open_session(cloud_link_config(at, sec), st.open_timeout))
    except zenoh.ZError as exc:
        raise SystemExit(
            f"agent {st.i}: error: no cloud listening at {', '.join(at)} within "
            f'{st.open_timeout:g} s (cloud.listen, or --cloud-connect; cloud.listen = "" sends '
            f"the accesses through the router): {exc}"
        ) from None


class NeighbourWatch:
    """The subscriptions on neighbour j's liveliness token and vehicle status, feeding the
    inbox as ``"alive"`` and ``"neighbour_status"``; :meth:`follow` moves them to another
    neighbour (from the process's loop, never from a callback)."""

    def __init__(self, session: Any, p: str, inbox: Inbox, j: int) -> None:
        self.session, self.p, self.inbox = session, p, inbox
        self.subs: list[Any] = []
        self.follow(j)

    def follow(self, j: int) -> None:
        self.close()
        sink, p = self.inbox.sink, self.p
        self.subs = [
            self.session.declare_subscriber(
                wire.status_key(p, j), direct(sink("neighbour_status", wake=False))
            ),
            self.session.liveliness().declare_subscriber(
                wire.alive_key(p, "agent", str(j)), direct(sink("alive")), history=True
            ),
        ]

    def close(self) -> None:
        for sub in self.subs:
            with contextlib.suppress(Exception):
                sub.undeclare()
        self.subs = []


def _declare(stack: contextlib.ExitStack, session: Any, channel: Any, agent: AgentProcess) -> None:
    """The subscribers that feed ``agent``'s inbox (statuses wait for the loop's next turn),
    the get of the cloud's ring and the liveliness token, undeclared when ``stack`` closes."""
    p, i, inbox = agent.p, agent.i, agent.inbox
    sink = inbox.sink
    subs = [
        session.declare_subscriber(wire.pose_key(p, i), direct(sink("pose"))),
        session.declare_subscriber(wire.status_key(p, i), direct(sink("status", wake=False))),
        session.declare_subscriber(wire.ring_key(p), direct(sink("ring"))),
        channel.declare_subscriber(wire.reply_key(p, i), direct(sink("reply"))),
    ]
    agent.watch = NeighbourWatch(session, p, inbox, agent.j)
    stack.callback(agent.watch.close)

    def ring_reply(reply: Any) -> None:
        if getattr(reply, "ok", None) is not None:
            inbox.put("ring", reply.ok)

    session.get(wire.ring_key(p), direct(ring_reply), timeout=RING_QUERY_S)
    subs.append(session.liveliness().declare_token(wire.alive_key(p, "agent", str(i))))
    for sub in subs:
        stack.callback(sub.undeclare)


def main(
    conf: Any,
    cfg: DeployConfig,
    st: AgentSettings,
    cloud_direct: Sequence[str] = (),
    security: tuple[Path, str] | None = None,
) -> int:
    """Run agent ``st.i`` until SIGINT/SIGTERM, then write ``<run-dir>/metrics/agent-i.json``.
    ``cloud_direct``: the cloud's direct link (empty: through the router); ``security``:
    (secrets folder, identity) to log in there with."""
    import zenoh

    zenoh.init_log_from_env_or("error")
    i = st.i
    inbox = Inbox()
    restore_signals = on_stop_signals(inbox.request_stop)
    rec = Recording(st.run_dir, f"agent-{i}", st.recording_id)
    gc_pauses = GcPauses()
    try:
        with contextlib.ExitStack() as stack:
            session = stack.enter_context(open_session(conf, st.open_timeout))
            channel = _access_session(stack, st, cloud_direct, security) if cloud_direct else None
            clock, synced, tracked = synced_clock(session, cfg, st)
            transport = ZenohTransport(session, channel or session, cfg, i, inbox)
            stack.callback(transport.undeclare)
            # µs of the wall clock: a restarted process continues above its predecessor
            shell = new_shell(cfg, i, transport, cmd_seq_start=time.time_ns() // 1000)
            agent = AgentProcess(cfg, shell, transport, inbox, clock, rec, tracked)
            _declare(stack, session, channel or session, agent)
            write_ready(st.ready_file, {"agent": i})
            gc_pauses.start()  # the start-up heap frozen: shorter collector pauses in flight
            agent.run()
    finally:
        restore_signals()
        rec.close()
        inbox.close()
    out = agent.metrics(synced)
    out["gc"] = gc_pauses.as_dict()
    (st.run_dir / "metrics").mkdir(parents=True, exist_ok=True)
    write_json(st.run_dir / "metrics" / f"agent-{i}.json", out, indent=1)
    return 0


def settings_from_args(args: Any) -> AgentSettings:
    return AgentSettings(
        i=args.id,
        run_dir=args.run_dir,
        ready_file=args.ready_file,
        epoch=args.epoch if args.epoch is not None else time.time(),
        clock_offset=args.clock_offset,
        recording_id=args.recording_id,
    )
