"""radio.startup and radio.vehicle_link: the pure retry / start-up machines, then real UDP
on loopback against a minimal test-local fake PX4 (a plain socket and pymavlink, defined in
this file).

One loop drives both ends (``select`` on both sockets, then poll / keepalive / service), so no
threads and no sleeps; every wait is a condition with a deadline.
"""

from __future__ import annotations

import itertools
import math
import select
import socket
import time
from collections.abc import Callable, Iterator

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from radio import mavlink_codec as codec
from radio.startup import CommandOutcome, CommandTracker, LinkState, OffboardStartup
from radio.vehicle_link import VehicleLink

ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
DENIED = mavlink2.MAV_RESULT_DENIED
IN_PROGRESS = mavlink2.MAV_RESULT_IN_PROGRESS
TEMP_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
SET_MODE = mavlink2.MAV_CMD_DO_SET_MODE
ARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
LAND = mavlink2.MAV_CMD_NAV_LAND
SETPOINT_TYPES = ("SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET")


def ack(command: int, result: int, target: int = 255) -> codec.CommandAck:
    return codec.CommandAck(1, command, result, target, 191)


# ================================================================ pure: CommandTracker


def test_tracker_retries_then_gives_up() -> None:
    tr = CommandTracker(timeout_s=0.3, max_retries=2)
    first = tr.submit(codec.arm_command(True), now=0.0)
    assert first.confirmation == 0 and tr.next_deadline() == pytest.approx(0.3)
    assert tr.expire(0.29) == ([], [])
    resend, gave_up = tr.expire(0.3)
    assert [c.confirmation for c in resend] == [1] and gave_up == []
    resend, _ = tr.expire(0.6)
    assert [c.confirmation for c in resend] == [2]
    resend, gave_up = tr.expire(0.9)
    assert resend == [] and gave_up == [CommandOutcome(ARM, None, 3)]
    assert (tr.sent, tr.retries, tr.next_deadline()) == (3, 2, None)


@pytest.mark.parametrize(
    ("acks", "expect"),
    [
        # (time, result) in order -> final outcome (or None), pending afterwards?
        ([(0.1, ACCEPTED)], (CommandOutcome(SET_MODE, ACCEPTED, 1), False)),
        ([(0.1, DENIED)], (CommandOutcome(SET_MODE, DENIED, 1), False)),
        ([(0.1, IN_PROGRESS)], (None, True)),
        ([(0.1, TEMP_REJECTED)], (None, True)),
        ([(0.1, IN_PROGRESS), (0.2, ACCEPTED)], (CommandOutcome(SET_MODE, ACCEPTED, 1), False)),
    ],
)
def test_tracker_ack_results(
    acks: list[tuple[float, int]], expect: tuple[CommandOutcome | None, bool]
) -> None:
    tr = CommandTracker(timeout_s=0.3, max_retries=5)
    tr.submit(codec.set_mode_command(), now=0.0)
    outcome = None
    for t, result in acks:
        outcome = tr.on_ack(ack(SET_MODE, result), t)
    assert (outcome, tr.is_pending(SET_MODE)) == expect
    assert tr.latency.count == len(acks) and tr.latency.last is not None


def test_tracker_in_progress_restarts_timer_and_rejection_is_remembered() -> None:
    tr = CommandTracker(timeout_s=0.3, max_retries=0)
    tr.submit(codec.set_mode_command(), now=0.0)
    tr.on_ack(ack(SET_MODE, IN_PROGRESS), 0.2)
    assert tr.expire(0.4) == ([], [])  # timer restarted at 0.2
    tr.on_ack(ack(SET_MODE, TEMP_REJECTED), 0.45)
    assert tr.expire(0.5) == ([], [CommandOutcome(SET_MODE, TEMP_REJECTED, 1)])


def test_tracker_unmatched_ack_and_latency() -> None:
    tr = CommandTracker()
    assert tr.on_ack(ack(LAND, ACCEPTED), 1.0) is None and tr.unmatched_acks == 1
    tr.submit(codec.land_command(), now=1.0)
    tr.on_ack(ack(LAND, ACCEPTED), 1.25)
    assert (tr.latency.last, tr.latency.mean, tr.latency.max) == pytest.approx((0.25,) * 3)


# ================================================================ pure: OffboardStartup


@pytest.mark.parametrize(
    ("events", "states", "commands"),
    [
        (
            [
                ("setpoints", 9),
                ("setpoints", 10),
                ("outcome", (SET_MODE, ACCEPTED)),
                ("outcome", (ARM, ACCEPTED)),
            ],
            ["streaming", "setting_mode", "arming", "ready"],
            [None, SET_MODE, ARM, None],
        ),
        (
            [("setpoints", 10), ("outcome", (ARM, ACCEPTED)), ("outcome", (SET_MODE, DENIED))],
            ["setting_mode", "setting_mode", "failed"],
            [SET_MODE, None, None],
        ),
        (
            [("setpoints", 12), ("outcome", (SET_MODE, ACCEPTED)), ("outcome", (ARM, None))],
            ["setting_mode", "arming", "failed"],
            [SET_MODE, ARM, None],
        ),
    ],
)
def test_startup_table(
    events: list[tuple[str, object]], states: list[str], commands: list[int | None]
) -> None:
    su = OffboardStartup(setpoints_before_mode=10)
    su.start()
    for (kind, arg), state, command in zip(events, states, commands, strict=True):
        if kind == "setpoints":
            out = su.on_setpoints(arg)  # type: ignore[arg-type]
        else:
            cid, result = arg  # type: ignore[misc]
            out = su.on_outcome(CommandOutcome(cid, result, 1))
        assert su.state.value == state
        assert (out.command if out else None) == command
    if su.state is LinkState.FAILED:
        assert su.reason


def test_startup_illegal_transition_raises() -> None:
    su = OffboardStartup()
    su.start()
    with pytest.raises(RuntimeError, match="start"):
        su.start()


# ================================================================ fake PX4 over UDP


class _Sink:
    def __init__(self) -> None:
        self.data = b""

    def write(self, b: bytes) -> None:
        self.data += bytes(b)


class FakePX4:
    """Just enough PX4: ACKs commands (some dropped or refused on request), grants OFFBOARD only
    with a fresh setpoint, falls back to AUTO.LOITER without setpoints, sends HEARTBEAT (10 Hz)
    and LOCAL_POSITION_NED (20 Hz) to whoever wrote to it last."""

    def __init__(self, sysid: int = 1, offboard_timeout_s: float = 1.0) -> None:
        self.sysid = sysid
        self.offboard_timeout_s = offboard_timeout_s
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.addr: tuple[str, int] = self.sock.getsockname()
        self._rx = mavlink2.MAVLink(None)
        self._rx.robust_parsing = True
        self._sink = _Sink()
        self._tx = mavlink2.MAVLink(self._sink, srcSystem=sysid, srcComponent=1)
        self.peer: tuple[str, int] | None = None
        self.setpoints: list[tuple[float, mavlink2.MAVLink_message]] = []
        self.commands: list[tuple[float, mavlink2.MAVLink_message]] = []
        self.drop_acks: dict[int, int] = {}
        self.refuse: dict[int, int] = {}
        self.bad_data = 0
        self.main_mode, self.sub_mode, self.armed = 3, 0, False  # POSCTL, disarmed
        self.position_ned = (2.0, 1.0, -1.5)
        self._next_heartbeat = self._next_position = 0.0

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, msg: mavlink2.MAVLink_message) -> None:
        self._tx.send(msg)
        self.send_raw(self._sink.data)
        self._sink.data = b""

    def send_raw(self, data: bytes) -> None:
        assert self.peer is not None
        self.sock.sendto(data, self.peer)

    def poll(self, now: float) -> None:
        while True:
            try:
                data, self.peer = self.sock.recvfrom(65535)
            except BlockingIOError:
                return
            for msg in self._rx.parse_buffer(data) or []:
                self._on_message(msg, now)

    def _on_message(self, msg: mavlink2.MAVLink_message, now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.bad_data += 1
        elif kind in SETPOINT_TYPES:
            assert msg.target_system == self.sysid
            self.setpoints.append((now, msg))
        elif kind == "COMMAND_LONG":
            self.commands.append((now, msg))
            result = self._execute(msg, now)
            if self.drop_acks.get(msg.command, 0) > 0:
                self.drop_acks[msg.command] -= 1
                return
            self.send(
                self._tx.command_ack_encode(
                    msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
                )
            )

    def _execute(self, msg: mavlink2.MAVLink_message, now: float) -> int:
        if msg.command in self.refuse:
            return self.refuse[msg.command]
        if msg.command == SET_MODE:
            fresh = bool(self.setpoints) and now - self.setpoints[-1][0] < 0.5
            if not fresh:
                return TEMP_REJECTED
            self.main_mode, self.sub_mode = int(msg.param2), int(msg.param3)
            return ACCEPTED
        if msg.command == ARM:
            self.armed = msg.param1 == 1.0
            return ACCEPTED
        if msg.command == LAND:
            self.main_mode, self.sub_mode = 4, 6  # AUTO.LAND
            return ACCEPTED
        return mavlink2.MAV_RESULT_UNSUPPORTED

    def service(self, now: float) -> None:
        last = self.setpoints[-1][0] if self.setpoints else -math.inf
        if self.main_mode == 6 and now - last > self.offboard_timeout_s:
            self.main_mode, self.sub_mode = 4, 3  # failsafe: AUTO.LOITER
        if self.peer is None:
            return
        if now >= self._next_heartbeat:
            base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if self.armed:
                base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
            custom = (self.main_mode << 16) | (self.sub_mode << 24)
            self.send(self._tx.heartbeat_encode(2, 12, base, custom, 4))
            self._next_heartbeat = now + 0.1
        if now >= self._next_position:
            x, y, z = self.position_ned
            self.send(self._tx.local_position_ned_encode(int(now * 1000) % 2**32, x, y, z, 0, 0, 0))
            self._next_position = now + 0.05

    def next_wakeup(self) -> float:
        return min(self._next_heartbeat, self._next_position)

    def commands_of(self, command: int) -> list[tuple[float, mavlink2.MAVLink_message]]:
        return [(t, m) for t, m in self.commands if m.command == command]

    def close(self) -> None:
        self.sock.close()


def drive(link: VehicleLink, fake: FakePX4, until: Callable[[], bool], timeout_s: float) -> bool:
    """Run both ends in one select loop until ``until()`` holds or ``timeout_s`` passes."""
    deadline = time.monotonic() + timeout_s
    while True:
        now = time.monotonic()
        if until():
            return True
        if now >= deadline:
            return False
        wake = min(link.next_wakeup(now), fake.next_wakeup(), deadline)
        select.select([link, fake], [], [], max(0.0, min(wake - now, 0.05)))
        now = time.monotonic()
        fake.poll(now)
        link.poll(now)
        link.keepalive(now)
        fake.service(now)


def run_for(link: VehicleLink, fake: FakePX4, seconds: float) -> None:
    drive(link, fake, lambda: False, seconds)


@pytest.fixture
def fake() -> Iterator[FakePX4]:
    px4 = FakePX4(sysid=1, offboard_timeout_s=0.3)
    try:
        yield px4
    finally:
        px4.close()


@pytest.fixture
def make_link(fake: FakePX4) -> Iterator[Callable[..., VehicleLink]]:
    links: list[VehicleLink] = []

    def make(**kw: object) -> VehicleLink:
        kw.setdefault("setpoints_before_mode", 5)
        link = VehicleLink(1, fake.addr, 0, **kw)  # type: ignore[arg-type]
        links.append(link)
        return link

    try:
        yield make
    finally:
        for link in links:
            link.close()


def start_ready(link: VehicleLink, fake: FakePX4, timeout_s: float = 3.0) -> None:
    link.start_offboard(time.monotonic())
    assert drive(link, fake, lambda: link.state in (LinkState.READY, LinkState.FAILED), timeout_s)
    assert link.state is LinkState.READY, link.failure_reason


# ================================================================ UDP tests


def test_offboard_startup_order_and_stats(fake: FakePX4, make_link) -> None:  # type: ignore[no-untyped-def]
    link = make_link()
    assert link.state is LinkState.IDLE
    start_ready(link, fake)
    assert drive(link, fake, lambda: bool(link.armed and link.offboard), 2.0)

    ((t_mode, mode_msg),) = fake.commands_of(SET_MODE)
    ((t_arm, arm_msg),) = fake.commands_of(ARM)
    before_mode = [t for t, _ in fake.setpoints if t <= t_mode]
    assert len(before_mode) >= 5 and before_mode[0] < t_mode < t_arm
    assert (mode_msg.param1, mode_msg.param2, mode_msg.param3) == (1.0, 6.0, 0.0)
    assert (arm_msg.param1, mode_msg.target_system, mode_msg.target_component) == (1.0, 1, 1)
    # Nothing commanded: the stream is a zero-velocity hold.
    first = fake.setpoints[0][1]
    assert first.type_mask == codec.MASK_VELOCITY_YAW_RATE and (first.vx, first.vy) == (0, 0)

    assert drive(link, fake, lambda: link.pose is not None, 1.0)
    assert link.pose is not None
    assert link.pose.position_enu == pytest.approx((1.0, 2.0, 1.5))  # fake sits at NED (2,1,-1.5)

    stats = link.stats(time.monotonic())
    assert stats["state"] == "ready"
    assert (stats["commands_sent"], stats["acks_received"], stats["command_retries"]) == (2, 2, 0)
    assert stats["setpoints_sent"] == len(fake.setpoints) > 0
    assert 0.0 < stats["ack_latency_last_s"] <= stats["ack_latency_max_s"] < 0.3
    assert 0.0 < stats["ack_latency_mean_s"] <= stats["ack_latency_max_s"]
    assert stats["telemetry_received"] > 0 and stats["heartbeats_received"] > 0
    assert 0.0 <= stats["last_heartbeat_age_s"] < 0.5
    assert stats["bad_data"] == 0 and stats["send_errors"] == 0


def test_the_local_position_rate_is_asked_for_and_a_refusal_changes_nothing(  # type: ignore[no-untyped-def]
    fake: FakePX4, make_link
) -> None:
    """``local_position_hz``: each start-up asks for LOCAL_POSITION_NED at that rate
    (MAV_CMD_SET_MESSAGE_INTERVAL, interval in µs); this fake answers UNSUPPORTED and the
    start-up goes on as without it."""
    link = make_link(local_position_hz=10.0)
    start_ready(link, fake)
    ((_, msg),) = fake.commands_of(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL)
    assert (msg.param1, msg.param2) == (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000.0)
    assert drive(link, fake, lambda: mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL in link.outcomes, 1.0)
    outcome = link.outcomes[mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL]
    assert outcome.result == mavlink2.MAV_RESULT_UNSUPPORTED and not outcome.accepted
    assert drive(link, fake, lambda: bool(link.armed and link.offboard), 2.0)
    assert not make_link().local_position_hz  # by default nothing is asked


def test_keepalive_rate_stays_above_2hz(fake: FakePX4, make_link) -> None:  # type: ignore[no-untyped-def]
    link = make_link(rate_hz=20.0)
    start_ready(link, fake)
    t0 = time.monotonic()
    n0 = len(fake.setpoints)
    # An agent commanding at a slow 4 Hz; the link must fill the gaps.
    next_cmd = t0
    deadline = t0 + 1.0
    while time.monotonic() < deadline:
        if time.monotonic() >= next_cmd:
            link.commander.send_velocity_world_setpoint(0.2, 0.1, 0.0, 10.0)
            next_cmd += 0.25
        until = min(next_cmd, deadline)
        drive(link, fake, lambda t=until: time.monotonic() >= t, 1.0)  # type: ignore[misc]
    times = [t for t, _ in fake.setpoints[n0:]]
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert max(gaps) < 0.5  # never below 2 Hz (PX4's limit)
    assert max(gaps) < 0.25  # with margin for a loaded test machine
    assert len(times) >= 15  # about the configured 20 Hz
    last = fake.setpoints[-1][1]
    assert (last.vx, last.vy, last.type_mask) == pytest.approx(
        (0.1, 0.2, codec.MASK_VELOCITY_YAW_RATE)
    )


def test_dropped_ack_is_retried(fake: FakePX4, make_link) -> None:  # type: ignore[no-untyped-def]
    fake.drop_acks[SET_MODE] = 1
    link = make_link(command_timeout_s=0.2)
    start_ready(link, fake)
    modes = fake.commands_of(SET_MODE)
    assert [m.confirmation for _, m in modes] == [0, 1]
    assert modes[1][0] - modes[0][0] >= 0.19  # the 0.2 s timeout, less receive-stamp jitter
    assert fake.commands_of(ARM)[0][0] > modes[1][0]
    stats = link.stats(time.monotonic())
    assert (stats["commands_sent"], stats["command_retries"], stats["acks_received"]) == (3, 1, 2)


@pytest.mark.parametrize(
    ("failing", "drop", "reason", "sent"),
    [
        (ARM, True, "COMPONENT_ARM_DISARM: no ACK after 3 attempts", 3),
        (SET_MODE, False, "DO_SET_MODE: DENIED after 1 attempt", 1),
    ],
)
def test_startup_failure_has_a_reason(  # type: ignore[no-untyped-def]
    fake: FakePX4, make_link, failing: int, drop: bool, reason: str, sent: int
) -> None:
    if drop:
        fake.drop_acks[failing] = 100
    else:
        fake.refuse[failing] = DENIED
    link = make_link(command_timeout_s=0.05, command_retries=2)
    link.start_offboard(time.monotonic())
    assert drive(link, fake, lambda: link.state is LinkState.FAILED, 3.0)
    assert link.failure_reason == reason
    assert len(fake.commands_of(failing)) == sent
    # Streaming goes on (PX4 would otherwise fail over); a restart is allowed.
    n = len(fake.setpoints)
    run_for(link, fake, 0.2)
    assert len(fake.setpoints) > n
    fake.drop_acks.clear()
    fake.refuse.clear()
    start_ready(link, fake)


def test_notify_setpoint_stop_ends_the_stream(fake: FakePX4, make_link) -> None:  # type: ignore[no-untyped-def]
    link = make_link()
    start_ready(link, fake)
    assert drive(link, fake, lambda: bool(link.offboard), 1.0)
    t_stop = time.monotonic()
    link.commander.send_notify_setpoint_stop(200)
    run_for(link, fake, 0.7)
    after = [t for t, _ in fake.setpoints if t > t_stop]
    assert after and max(after) <= t_stop + 0.2 + 0.15  # kept valid ~200 ms, then silence
    assert max(after) >= t_stop + 0.05
    assert drive(link, fake, lambda: link.offboard is False, 1.0)  # PX4 dropped out
    # A new setpoint resumes streaming.
    n = len(fake.setpoints)
    link.commander.send_velocity_world_setpoint(0, 0, 0, 0)
    run_for(link, fake, 0.3)
    assert len(fake.setpoints) - n >= 4


def test_position_mode_streams_integrated_goals(fake: FakePX4, make_link) -> None:  # type: ignore[no-untyped-def]
    link = make_link(mode="position")
    start_ready(link, fake)
    assert drive(link, fake, lambda: link.pose is not None, 1.0)
    t0 = time.monotonic()
    link.commander.send_velocity_world_setpoint(0.5, 0.0, 0.0, 0.0)  # east, 0.5 m/s
    run_for(link, fake, 1.0)
    t1 = time.monotonic()
    goals = [(t, m) for t, m in fake.setpoints if t >= t0]
    assert all(m.type_mask == codec.MASK_POSITION_YAW for _, m in goals)
    assert len(goals) >= 15
    east = [m.y for _, m in goals]  # NED y = east
    assert east[0] == pytest.approx(1.0, abs=1e-6)  # anchored at the pose (ENU x = 1)
    assert all(b >= a for a, b in itertools.pairwise(east))
    assert east[-1] - east[0] == pytest.approx(0.5 * (t1 - t0), abs=0.1)
    assert {(m.x, m.z) for _, m in goals} == {(2.0, -1.5)}


def test_junk_is_counted_and_the_link_survives(fake: FakePX4, make_link) -> None:  # type: ignore[no-untyped-def]
    link = make_link()
    start_ready(link, fake)
    fake.send_raw(b"\x00\x01 not mavlink")
    fake.send_raw(b"\xfd\x09\x00")  # truncated frame
    assert drive(link, fake, lambda: link.stats(time.monotonic())["bad_data"] >= 2, 1.0)
    n = link.stats(time.monotonic())["heartbeats_received"]
    assert drive(link, fake, lambda: link.stats(time.monotonic())["heartbeats_received"] > n, 1.0)
    assert fake.bad_data == 0


def test_land_command_is_acked(fake: FakePX4, make_link) -> None:  # type: ignore[no-untyped-def]
    link = make_link()
    start_ready(link, fake)
    link.land(time.monotonic())
    assert drive(link, fake, lambda: LAND in link.outcomes, 1.0)
    assert link.outcomes[LAND].accepted
    ((_, msg),) = fake.commands_of(LAND)
    assert math.isnan(msg.param4)
    assert drive(
        link, fake, lambda: link.heartbeat is not None and link.heartbeat.main_mode == 4, 1.0
    )


def test_constructor_checks() -> None:
    with pytest.raises(ValueError, match="rate_hz"):
        VehicleLink(1, ("127.0.0.1", 9), rate_hz=2.0)
    with pytest.raises(ValueError, match="sysid"):
        VehicleLink(0, ("127.0.0.1", 9))


def test_a_transport_takes_over_the_links_datagrams() -> None:
    class Recorder:
        def __init__(self, sock: socket.socket) -> None:
            self.sock, self.sent, self.closed = sock, [], False

        def fileno(self) -> int:
            return self.sock.fileno()

        def getsockname(self) -> object:
            return self.sock.getsockname()

        def recv(self, bufsize: int) -> bytes:
            return self.sock.recv(bufsize)

        def sendto(self, frame: bytes, addr: object) -> int:
            self.sent.append((frame, addr))
            return len(frame)

        def close(self) -> None:
            self.closed = True
            self.sock.close()

    link = VehicleLink(1, ("127.0.0.1", 9), 0)
    rec = Recorder(link.socket)
    link.use_transport(rec)
    with pytest.raises(RuntimeError, match="transport"):
        link.socket  # noqa: B018
    link.start_offboard(0.0)
    link.poll(0.0)
    link.keepalive(0.1)
    assert rec.sent and all(addr == ("127.0.0.1", 9) for _, addr in rec.sent)
    assert rec.sent[0][0][0] == 0xFD  # MAVLink 2 frames
    link.close()
    assert rec.closed
