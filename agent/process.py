"""The agent process: one OS process per agent, the shell of :mod:`agent.shell` on Zenoh.

Zenoh callbacks decode and enqueue; ONE loop drains the inbox into the shell and calls
``shell.tick`` at the shell's next wake-up. The cloud's replies on the access channel are the
exception: Zenoh's callback hands each to the shell at once (the download's reply sends the
upload from there), under a lock the loop holds whenever it touches the shell, so an access
does not wait for the loop to wake up twice (docs/RUNTIME.md).
Keys (``deploy.base.wire``, p = circumnav/<fleet>): subscribes ``{p}/mocap/pose/{i}`` (or the
radio's telemetry poses), ``{p}/radio/status/{i}`` and its neighbour's ``{p}/radio/status/{j}``;
queries ``{p}/world/bearing/{i}``; accesses the cloud on ``{p}/cloud/req/{i}`` (publishes) and
``{p}/cloud/rep/{i}`` (subscribes), or with ``cloud.access = "queries"`` by gets on
``{p}/cloud/row/{j}`` and ``{p}/cloud/write/{i}``; publishes ``{p}/radio/cmd/{i}``,
``{p}/agent/telemetry/{i}``, ``{p}/agent/event/{i}``; liveliness token ``{p}/alive/agent/{i}``,
and watches ``{p}/alive/agent/{j}`` of its neighbour.

With ``fastpath.enabled`` (:mod:`deploy.base.fastpath`) its poses come as datagrams on a UDP port it
advertises on ``{p}/fast/pose/{i}`` instead of ``mocap/pose/{i}`` (its loop then waits in
``select`` on that socket and a wake-up pipe: :mod:`agent.inbox`), and its commands go as
datagrams to the port its radio advertises on ``{p}/fast/cmd/<radio>`` (on ``radio/cmd/{i}``
until it has heard it).  With ``fastpath.cloud`` as well, its accesses go as ``FastRequest``
datagrams to the port the cloud advertises on ``{p}/fast/cloud`` (on ``cloud/req/{i}`` until it
has heard it), and the replies come back on its socket.
"""

from __future__ import annotations

import contextlib
import json
import math
import queue
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

from agent.clock_sync import ClockEstimate, ClockSample, ClockTracker, estimate
from agent.core.row import CloudRow
from agent.inbox import FastInbox, answer_of
from agent.shell import AgentShell
from deploy.base import fastpath, wire
from deploy.base.config import DeployConfig
from deploy.base.fastpath import AddressBook
from deploy.base.linkmodel import LinkModel
from deploy.base.recording import Recording
from deploy.base.session import (
    GcPauses,
    MissionClock,
    cloud_link_config,
    control_params,
    direct,
    open_session,
    write_ready,
)

_STOP = ("stop", None, None)
MAX_BATCH = 256
"""Inputs taken off the inbox per turn of the loop at most."""


class ZenohTransport:
    """:class:`agent.shell.Transport` over a Zenoh session; replies land in ``inbox``.

    ``access``: ``"channel"`` -- cloud requests are ``RowRequest`` / ``RowUpload`` messages on
    ``cloud/req/i``, answered on ``cloud/rep/i`` (the cloud's request number is the shell's);
    ``"queries"`` -- gets on ``cloud/row/j`` and ``cloud/write/i``.  Either way the shell sees
    ``("reply", req_id, message or None)``.  ``channel``: a second session, on the direct link
    to the cloud, that carries the access channel (None: ``session``, through the router)."""

    def __init__(
        self,
        session: Any,
        p: str,
        i: int,
        inbox: queue.SimpleQueue[Any],
        timeout: float,
        access: str = "channel",
        channel: Any = None,
        fast_cmd: tuple[socket.socket, AddressBook, str] | None = None,
        fast_cloud: tuple[socket.socket, AddressBook] | None = None,
    ) -> None:
        self.s, self.p, self.i, self.inbox = session, p, i, inbox
        self.fast_cmd = fast_cmd
        """(socket, the radios' addresses, this agent's radio): commands as datagrams."""
        self.fast_cloud = fast_cloud
        """(socket, the cloud's address under "cloud"): the access channel as datagrams; the
        replies come back on the socket (:class:`agent.inbox.FastInbox`)."""
        self.commands_fast = self.commands_zenoh = self.fast_errors = 0
        self.requests_fast = self.requests_zenoh = 0
        self.timeout = timeout
        self.cmd = session.declare_publisher(wire.cmd_key(p, i))
        self.tel = session.declare_publisher(wire.telemetry_key(p, i))
        self.evt = session.declare_publisher(wire.event_key(p, i))
        self.bad_replies = 0
        self.serve_reply: Callable[[int, Any], None] | None = None
        """Where channel replies go, in Zenoh's callback (None: into the inbox)."""
        self.channel = access == "channel"
        if self.channel:  # on the direct link's session ``channel`` if there is one
            via = channel if channel is not None else session
            self.req = via.declare_publisher(wire.request_key(p, i))
            self.rep = via.declare_subscriber(wire.reply_key(p, i), direct(self._on_reply))

    def _on_reply(self, sample: Any) -> None:
        try:
            reply = wire.decode(sample.payload.to_bytes(), wire.CloudReply)
        except wire.WireError:
            self.bad_replies += 1
            return
        body = answer_of(reply)
        if self.serve_reply is not None:
            self.serve_reply(reply.req, body)
        else:
            self.inbox.put(("reply", reply.req, body))

    def _cb(self, req_id: int, expected: tuple[type, ...]) -> Any:
        def on_reply(reply: Any) -> None:
            try:
                ok = reply.ok
                if ok is None:
                    msg: Any = None
                else:
                    msg = wire.decode(ok.payload.to_bytes())
                    if not isinstance(msg, expected):
                        msg = None
            except wire.WireError:
                msg = None
            self.inbox.put(("reply", req_id, msg))

        return on_reply

    def _get(
        self, key: str, req_id: int, expected: tuple[type, ...], payload: bytes | None
    ) -> None:
        self.s.get(
            key, direct(self._cb(req_id, expected)), payload=payload, timeout=2 * self.timeout
        )

    def request_bearing(self, req_id: int, msg: wire.BearingRequest) -> None:
        self._get(wire.bearing_key(self.p, self.i), req_id, (wire.Bearing,), wire.encode(msg))

    def _send_request(self, msg: wire.RowRequest | wire.RowUpload) -> None:
        """``msg`` on the access channel: as a datagram once the cloud's address is known
        (``fast_cloud``), else on Zenoh."""
        if self.fast_cloud is not None:
            sock, book = self.fast_cloud
            to = book.to.get("cloud")
            if to is not None:
                try:
                    sock.sendto(wire.encode(wire.FastRequest(self.i, msg)), to)
                    self.requests_fast += 1
                    return
                except OSError:  # the socket's buffer full: Zenoh carries this one
                    self.fast_errors += 1
        self.requests_zenoh += 1
        self.req.put(wire.encode(msg))

    def request_row(self, req_id: int, agent: int) -> None:
        if self.channel:
            self._send_request(wire.RowRequest(req_id, agent))
            return
        key = wire.row_selector(self.p, agent, reader=self.i)
        self._get(key, req_id, (CloudRow, wire.NoRow), None)

    def write_row(self, req_id: int, row: CloudRow) -> None:
        if self.channel:
            self._send_request(wire.RowUpload(req_id, row))
            return
        self._get(wire.write_key(self.p, self.i), req_id, (wire.WriteAck,), wire.encode(row))

    def publish_command(self, cmd: wire.VelocityCommand) -> None:
        payload = wire.encode(cmd)
        if self.fast_cmd is not None:
            sock, book, radio = self.fast_cmd
            to = book.to.get(radio)
            if to is not None:
                try:
                    sock.sendto(payload, to)
                    self.commands_fast += 1
                    return
                except OSError:  # the radio gone or its buffer full: Zenoh carries this one
                    self.fast_errors += 1
        self.commands_zenoh += 1
        self.cmd.put(payload)

    def publish_telemetry(self, msg: wire.AgentTelemetry) -> None:
        self.tel.put(wire.encode(msg))

    def publish_event(self, msg: wire.AgentEvent) -> None:
        self.evt.put(wire.encode(msg))


@dataclass(frozen=True, slots=True)
class AgentSettings:
    i: int
    run_dir: Path
    ready_file: Path | None
    epoch: float
    clock_offset: float = 0.0
    recording_id: str | None = None
    open_timeout: float = 10.0


def _links(cfg: DeployConfig, name: str, i: int) -> tuple[LinkModel, LinkModel] | None:
    sec = getattr(cfg.links, name)
    model = sec.model()
    if model.is_perfect:
        return None
    return (
        LinkModel(model, cfg.links.rng(name, i, 0)),
        LinkModel(model, cfg.links.rng(name, i, 1)),
    )


def clock_reading(reply: Any) -> float | None:
    """The world's mission time in a reply of its clock queryable (None: an error or junk)."""
    try:
        return float(wire.decode(reply.ok.payload.to_bytes(), wire.ClockReading).t)
    except (wire.WireError, AttributeError):
        return None


def sync_clock(
    session: Any, p: str, i: int, clock: MissionClock, cfg: DeployConfig, budget_s: float = 3.0,
    keep: list[ClockSample] | None = None,
) -> ClockEstimate | None:
    """Round trips to the world's clock (``cfg.clock.samples`` of them, within ``budget_s``),
    and the offset of the fastest one (:mod:`agent.clock_sync`); None when the world did not
    answer fast enough (the agent then runs on its own clock, with a warning).  ``keep``:
    where the round trips go too (the in-flight tracker starts from them)."""
    samples: list[ClockSample] = [] if keep is None else keep
    deadline = time.monotonic() + budget_s
    key = wire.clock_key(p, i)
    while len(samples) < cfg.clock.samples and time.monotonic() < deadline:
        sent = clock.now()
        replies = list(session.get(key, timeout=0.5))
        received = clock.now()
        for reply in replies[:1]:
            server = clock_reading(reply)
            if server is not None:
                samples.append(ClockSample(sent, server, received))
        if not replies:
            time.sleep(0.05)  # no world yet
    return estimate(samples, cfg.clock.max_rtt_s)


class TrackedClock:
    """Mission time: the agent's ``local`` clock plus the offset its :class:`ClockTracker`
    slews towards the world's clock (``clock.resync_s``).  Thread-safe: the loop and a
    channel reply's callback both read it."""

    def __init__(self, local: MissionClock, tracker: ClockTracker) -> None:
        self.local, self.tracker = local, tracker
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            t = self.local.now()
            return t + self.tracker.offset(t)

    def add(self, sample: ClockSample) -> bool:
        with self._lock:
            return self.tracker.add(sample)


def coalesce_poses(
    batch: list[tuple[str, Any, Any]], takes: Callable[[wire.Pose], bool]
) -> tuple[list[tuple[str, Any, Any]], int]:
    """The inputs of ``batch`` (``(kind, req_id, msg)``, in arrival order) with only the
    newest (highest ``seq``) of the poses that the shell ``takes``, put first, and how many of
    those were left out.  Poses it does not take stay where they are (the shell drops and
    counts them); every other input keeps its order and sees the freshest pose there is (a
    left-out pose is one the mocap might as well have dropped)."""
    if len(batch) <= 1:  # the common turn: one pose
        return batch, 0
    usable = [item for item in batch if item[0] == "pose" and takes(item[2])]
    if len(usable) <= 1:
        return batch, 0
    newest = max(usable, key=lambda item: item[2].seq)
    usable_ids = {id(item) for item in usable}
    rest = [item for item in batch if id(item) not in usable_ids]
    return [newest, *rest], len(usable) - 1


class StatusFilter:
    """Passes a vehicle's status on to the loop only when it says something new to the shell.

    The radio reported each vehicle ten times a second (now: on a change, else once a second),
    and each agent follows two of them (its own and its neighbour's): 20 wake-ups a second of
    its loop, a fifth of an agent's at 50 poses/s. The shell acts on a status through what it
    decides from (``on_vehicle``: link, armed, mode, stream; ``on_neighbour_vehicle``: stream
    and its ``since``), and a status equal to the last one in those fields changes nothing
    there; its counters and its time are for the radio's readers. Such a status is counted and
    left in Zenoh's callback.
    """

    def __init__(self) -> None:
        self.last: tuple[Any, ...] | None = None
        self.unchanged = 0

    def news(self, status: wire.VehicleStatus) -> bool:
        """True: hand ``status`` to the shell; False: it repeats the last one passed."""
        key = wire.status_says(status)
        if key == self.last:
            self.unchanged += 1
            return False
        self.last = key
        return True


def command_lead(cfg: DeployConfig) -> float:
    """How far ahead [s] a velocity command is computed: the vehicle's velocity lag
    (second-order model) plus the fixed delays of the links a command crosses on its way
    (agent -> radio, radio -> vehicle).  A command that arrives that late then points where
    the agent will be, not where it was (docs/FAULTS.md, radio delay)."""
    lag = cfg.vehicles.tau_v_s if cfg.vehicles.model == "second_order" else 0.0
    return lag + cfg.links.command.delay_s + cfg.links.mavlink.delay_s


def radio_of(cfg: DeployConfig, i: int) -> str:
    """The name of the radio that serves agent ``i``."""
    return next(r.name for r in cfg.radios if i in r.agents)


def takes_fast_poses(cfg: DeployConfig, i: int) -> bool:
    """Whether agent ``i`` takes its poses as datagrams from the world (``fastpath``): its
    vehicle is emulated and its poses come from the mocap (a real vehicle's come from the lab's
    mocap bridge on Zenoh, and telemetry poses from the radio on Zenoh)."""
    return (cfg.fastpath.enabled and cfg.vehicles.pose_source == "mocap"
            and i not in {r.agent for r in cfg.vehicles.real})


def main(
    conf: Any,
    cfg: DeployConfig,
    st: AgentSettings,
    cloud_direct: Sequence[str] = (),
    security: tuple[Path, str] | None = None,
) -> int:
    """Run agent ``st.i`` until SIGINT/SIGTERM.  ``cloud_direct``: endpoints of the cloud's
    direct link for the access channel (empty: the channel goes through the router);
    ``security``: (secrets folder, identity) to log in there with, as on the router."""
    import zenoh

    zenoh.init_log_from_env_or("error")
    p = cfg.key_prefix
    i = st.i
    if not 1 <= i <= cfg.fleet.n:
        raise SystemExit(f"--id {i}: expected an agent id in 1..{cfg.fleet.n}")
    clock = MissionClock(st.epoch, st.clock_offset)
    fast_poses = takes_fast_poses(cfg, i)
    fast_sock = fastpath.bind(cfg.fastpath.host) if cfg.fastpath.enabled else None
    fast_inbox = FastInbox(fast_sock) if fast_poses and fast_sock is not None else None
    inbox: Any = fast_inbox if fast_inbox is not None else queue.SimpleQueue()
    rec = Recording(st.run_dir, f"agent-{i}", st.recording_id)

    def on_signal(signum: int, frame: FrameType | None) -> None:
        inbox.put(_STOP)

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)
    j = i % cfg.fleet.n + 1
    with contextlib.ExitStack() as sessions:
        session = sessions.enter_context(open_session(conf, st.open_timeout))
        channel = None
        if cloud_direct:
            try:
                channel = sessions.enter_context(
                    open_session(cloud_link_config(cloud_direct, security), st.open_timeout)
                )
            except zenoh.ZError as exc:
                raise SystemExit(
                    f"agent {i}: error: no cloud listening at {', '.join(cloud_direct)} within "
                    f"{st.open_timeout:g} s (cloud.listen, or --cloud-connect; cloud.listen = "
                    f'"" sends the accesses through the router): {exc}'
                ) from None
        trips: list[ClockSample] = []
        synced = sync_clock(session, p, i, clock, cfg, keep=trips) if cfg.clock.sync else None
        tracked: TrackedClock | None = None
        if cfg.clock.sync and cfg.clock.resync_s > 0:  # read the world's clock, kept up to date
            tracker = ClockTracker(synced, trips, cfg.clock.max_rtt_s, cfg.clock.slew_rate)
            clock = tracked = TrackedClock(clock, tracker)
        elif synced is not None:  # read the world's clock from now on
            clock = MissionClock(st.epoch, st.clock_offset + synced.offset)
        if cfg.clock.sync and synced is None:
            later = ("until a round trip in flight is faster (clock.resync_s)" if tracked
                     is not None else "")
            print(
                f"agent {i}: warning: no round trip to the world's clock within "
                f"clock.max_rtt_s = {cfg.clock.max_rtt_s} s; running on the local clock "
                + later,
                file=sys.stderr,
            )
        radio = radio_of(cfg, i)
        radios = AddressBook(lambda key: key.rsplit("/", 1)[1])
        cloud_at = AddressBook(lambda key: "cloud")
        fast_cloud = (fast_inbox is not None and cfg.fastpath.cloud_datagrams()
                      and cfg.cloud.access == "channel")
        transport = ZenohTransport(
            session, p, i, inbox, cfg.cloud.request_timeout_s, cfg.cloud.access, channel,
            fast_cmd=None if fast_sock is None else (fast_sock, radios, radio),
            fast_cloud=(fast_inbox.sock, cloud_at) if fast_cloud and fast_inbox else None,
        )
        shell = AgentShell(
            i,
            control_params(cfg),
            transport,
            request_timeout=cfg.cloud.request_timeout_s,
            control_period=1.0 / cfg.rates.control_hz,
            command_hold=cfg.rates.agent_pose_period,
            telemetry_period=1.0 / cfg.rates.telemetry_hz,
            altitude=cfg.vehicles.altitude_m,
            velocity_lead=command_lead(cfg),
            start_time=0.0,
            cloud_link=_links(cfg, "cloud", i),
            # microseconds of the wall clock: a restarted process's commands continue above
            # its predecessor's (100 commands/s against 10^6 numbers/s)
            cmd_seq_start=time.time_ns() // 1000,
            request_copies=cfg.cloud.request_copies,
            loss_memory=cfg.cloud.loss_memory_s,
            # links.bearing is applied by the world (the sensor's side), links.mocap by the
            # world, links.command and links.mavlink by the radio bridge: each link once.
        )

        def on_pose(sample: Any) -> None:
            try:
                inbox.put(("pose", None, wire.decode(sample.payload.to_bytes(), wire.Pose)))
            except wire.WireError:
                inbox.put(("bad", None, None))

        filters = {"status": StatusFilter(), "neighbour_status": StatusFilter()}

        def status_cb(kind: str, agent: int) -> Any:
            news = filters[kind].news

            def on_status(sample: Any) -> None:
                try:
                    status = wire.decode(sample.payload.to_bytes(), wire.VehicleStatus)
                except wire.WireError:
                    inbox.put(("bad", None, None))
                    return
                if status.agent != agent:
                    inbox.put(("bad", None, None))
                elif news(status):
                    inbox.put((kind, None, status))

            return on_status

        def on_alive(sample: Any) -> None:
            inbox.put(("alive", None, sample.kind == zenoh.SampleKind.PUT))

        subs = [
            session.declare_subscriber(wire.status_key(p, i), direct(status_cb("status", i))),
            session.declare_subscriber(
                wire.status_key(p, j), direct(status_cb("neighbour_status", j))
            ),
            session.liveliness().declare_subscriber(
                wire.alive_key(p, "agent", str(j)), on_alive, history=True
            ),
        ]
        if fast_inbox is None:  # else the world sends them to the socket (deploy.base.fastpath)
            subs.append(session.declare_subscriber(wire.pose_key(p, i), direct(on_pose)))
        advertiser = None
        if fast_sock is not None:
            subs.append(session.declare_subscriber(
                wire.fast_cmd_key(p, radio), direct(radios.on_sample)))
        if transport.fast_cloud is not None:
            subs.append(session.declare_subscriber(
                wire.fast_cloud_key(p), direct(cloud_at.on_sample)))
        if fast_inbox is not None:
            pub = session.declare_publisher(wire.fast_pose_key(p, i))
            subs.append(pub)
            advertiser = fastpath.Advertiser(pub.put, fastpath.address_of(fast_inbox.sock))
            advertiser.due(time.monotonic())  # before the ready file: the world sends at once
        token = session.liveliness().declare_token(wire.alive_key(p, "agent", str(i)))
        write_ready(st.ready_file, {"agent": i})
        gc_pauses = GcPauses()
        gc_pauses.start()  # the start-up heap frozen: shorter collector pauses in flight
        bad = 0
        last_status: tuple[bool, str, bool] | None = None

        recording = rec.enabled

        def _handle(kind: str, req_id: Any, msg: Any, now: float) -> None:
            nonlocal bad, last_status
            if kind == "pose":
                shell.on_pose(now, msg)
                if recording and shell.counters.poses % 10 == 0:
                    rec.point(now, f"agents/{i}/position", (msg.x, msg.y, msg.z))
            elif kind == "reply":
                shell.on_reply(now, req_id, msg)
            elif kind == "status":
                shell.on_vehicle(now, msg)
                key = (msg.armed, msg.mode, msg.link_ok)
                if key != last_status:
                    transport.publish_event(
                        wire.AgentEvent(
                            i,
                            now,
                            "vehicle",
                            f"armed={msg.armed} mode={msg.mode} link={msg.link_ok}",
                        )
                    )
                    last_status = key
            elif kind == "neighbour_status":
                shell.on_neighbour_vehicle(now, msg)
            elif kind == "alive":
                shell.on_neighbour(now, msg)
                transport.publish_event(
                    wire.AgentEvent(
                        i, now, "neighbour_joined" if msg else "neighbour_left", f"agent {j}"
                    )
                )
            elif kind == "clock" and tracked is not None:
                tracked.add(msg)
            elif kind == "bad":
                bad += 1

        superseded = 0  # poses left out: a newer one waited in the same batch
        stop = False
        shell_lock = threading.Lock()  # the shell: the loop, or a channel reply's callback

        def serve_reply(req_id: int, body: Any) -> None:
            with shell_lock:
                shell.on_reply(clock.now(), req_id, body)
            inbox.put(("replied", None, None))  # the loop re-plans its next wake-up

        transport.serve_reply = serve_reply
        next_resync = time.monotonic() + cfg.clock.resync_s

        def ask_clock() -> None:  # one in-flight round trip to the world's clock
            assert tracked is not None
            sent = tracked.local.now()

            def on_reading(reply: Any) -> None:
                received = tracked.local.now()
                server = clock_reading(reply)
                if server is not None:  # else this round trip does not count
                    inbox.put(("clock", None, ClockSample(sent, server, received)))

            session.get(wire.clock_key(p, i), direct(on_reading), timeout=0.5)

        recorded = 0  # accesses handed to the recording so far
        quiet = True  # no access out (the recording waits for such a moment)
        while True:
            with shell_lock:
                now = clock.now()
                wait = min(max(shell.next_wakeup(now) - now, 0.0), 0.05)
            # whatever else has arrived meanwhile, handled before one tick, with only the
            # newest pose: a loop that falls behind catches up at once instead of answering
            # stale poses one by one
            if fast_inbox is not None:
                batch = fast_inbox.wait(wait, MAX_BATCH)
                if advertiser is not None:
                    advertiser.due(time.monotonic())
            else:
                try:
                    batch = [inbox.get(timeout=wait)]
                except queue.Empty:
                    batch = []
                with contextlib.suppress(queue.Empty):
                    while len(batch) < MAX_BATCH:
                        batch.append(inbox.get_nowait())
            if tracked is not None and (mono := time.monotonic()) >= next_resync:
                next_resync = mono + cfg.clock.resync_s
                ask_clock()
            with shell_lock:
                now = clock.now()
                batch, skipped = coalesce_poses(batch, shell.takes_pose)
                superseded += skipped
                for kind, req_id, msg in batch:
                    if kind == "stop":
                        stop = True
                        break
                    if kind != "replied":
                        _handle(kind, req_id, msg, now)
                if stop:
                    break
                shell.tick(now)
                if recording:
                    for a in shell.accesses[recorded:]:  # each once, at its own time
                        if a.beta_hat is not None:
                            rec.series(a.t, f"beta_hat/{i}", a.beta_hat)
                        rec.series(a.t, f"omega/{i}", a.omega)
                        rec.note(a.t, f"events/agent-{i}", "access")
                    recorded = len(shell.accesses)
                    quiet = not shell.cloud_busy
            if recording and quiet:  # rerun's calls wait for a moment with no access out
                rec.send_due(now)  # (the recording is the loop's alone: outside the lock)
        transport.serve_reply = None
        token.undeclare()
        for sub in subs:
            sub.undeclare()
    rec.close()
    if fast_inbox is not None:
        fast_inbox.close()
    if fast_sock is not None:
        fast_sock.close()
    with shell_lock:  # a reply's callback that was running when the sessions closed is done
        out = shell.metrics()
    out["bad_inputs"] = bad
    out["undecodable_replies"] = transport.bad_replies  # on the access channel
    out["poses_superseded"] = superseded
    out["statuses_unchanged"] = {k: f.unchanged for k, f in filters.items()}
    out["gc"] = gc_pauses.as_dict()
    if fast_sock is not None:
        out["fast"] = {
            "poses": fast_inbox.poses if fast_inbox is not None else 0,
            "bad_datagrams": fast_inbox.bad if fast_inbox is not None else 0,
            "commands": transport.commands_fast,
            "commands_on_zenoh": transport.commands_zenoh,
            "cloud_requests": transport.requests_fast,
            "cloud_requests_on_zenoh": transport.requests_zenoh,
            "cloud_replies": fast_inbox.replies if fast_inbox is not None else 0,
            "cloud_address": list(cloud_at.to.get("cloud", ())),
            "send_errors": transport.fast_errors,
            "radio_address": list(radios.to.get(radio, ())),
            "advertised": advertiser.sent if advertiser is not None else 0,
        }
    out["clock"] = {
        "synced": synced is not None,
        "offset_s": synced.offset if synced else 0.0,
        "error_bound_s": synced.error_bound if synced else None,
        "samples": synced.samples if synced else 0,
    }
    if tracked is not None:  # in flight (clock.resync_s): where the offset ended
        tr = tracked.tracker
        out["clock"]["tracked"] = {
            "round_trips": tr.accepted,
            "untrusted": tr.rejected,
            "offset_s": tr.offset(tracked.local.now()),
            "error_bound_s": tr.error_bound if math.isfinite(tr.error_bound) else None,
            "slewed_s": tr.slewed,
        }
    (st.run_dir / "metrics").mkdir(parents=True, exist_ok=True)
    (st.run_dir / "metrics" / f"agent-{i}.json").write_text(json.dumps(out, indent=1))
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
