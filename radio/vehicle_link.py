"""One MAVLink vehicle over one non-blocking UDP socket, no thread: the bridge's loop selects on
:meth:`VehicleLink.fileno`, then calls ``poll`` and ``keepalive``."""

from __future__ import annotations

import math
import socket
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from radio.commander import Commander, CommanderMode, StreamStop
from radio.mavlink_codec import (
    Attitude,
    CommandAck,
    CommandLong,
    Decoder,
    Encoder,
    Heartbeat,
    LocalPosition,
    Received,
    land_command,
    message_interval_command,
)
from radio.startup import (
    CommandOutcome,
    CommandTracker,
    KeepAlive,
    LinkState,
    OffboardStartup,
    keepalive_action,
)
from radio.transport import Transport, bind_udp

_RESEND_FRACTION = 0.95
"""Re-send once 95 % of the stream period has passed, so loop latency cannot push the stream
below the configured rate."""
_SOURCE_SYSTEM = 255  # this link's MAVLink system id (a ground station's)
_MAX_DATAGRAMS_PER_POLL = 256
_COUNTS = (
    "datagrams_received",
    "heartbeats_received",
    "acks_received",
    "acks_foreign",
    "telemetry_received",
    "attitude_received",
    "send_errors",
    "recv_errors",
)


class VehicleLink:
    """One vehicle: a UDP socket, a :class:`Commander`, telemetry, the OFFBOARD start-up."""

    def __init__(
        self,
        sysid: int,
        vehicle_addr: tuple[str, int],
        local_port: int = 0,
        *,
        local_host: str = "127.0.0.1",
        mode: CommanderMode = "velocity",
        rate_hz: float = 20.0,
        setpoints_before_mode: int = 10,
        command_timeout_s: float = 0.3,
        command_retries: int = 5,
        local_position_hz: float = 0.0,
    ) -> None:
        if not 1 <= sysid <= 255:
            raise ValueError(f"sysid must be in 1..255, got {sysid}")
        if not (math.isfinite(rate_hz) and rate_hz > 2.0):
            raise ValueError(f"rate_hz must be > 2 (PX4 needs more than 2 Hz), got {rate_hz!r}")
        self.vehicle_addr = vehicle_addr
        self.local_position_hz = local_position_hz
        self._resend_after = _RESEND_FRACTION / rate_hz
        self._tracker = CommandTracker(command_timeout_s, command_retries)
        self._startup = OffboardStartup(setpoints_before_mode)
        self._encoder = Encoder(target_system=sysid, source_system=_SOURCE_SYSTEM)
        self._decoder = Decoder(system=sysid)
        self.commander = Commander(self._write, encoder=self._encoder, mode=mode)
        """cflib-style Commander whose ``send_packet`` writes to this link's socket."""
        self._sock: socket.socket | Transport = bind_udp(local_host, local_port)
        self._prev_now: float | None = None
        self._seen_setpoints = 0
        self._last_setpoint_at: float | None = None
        self._seen_stop: StreamStop | None = None
        self._stop_at: float | None = None
        self._startup_base = 0
        self.heartbeat: Heartbeat | None = None
        self._hb_at: float | None = None
        self.pose: LocalPosition | None = None  # Latest LOCAL_POSITION_NED, in ENU.
        self._pose_at: float | None = None
        self.outcomes: dict[int, CommandOutcome] = {}  # The latest final outcome per command id.
        self._counts = dict.fromkeys(_COUNTS, 0)

    @property
    def state(self) -> LinkState:
        return self._startup.state

    @property
    def failure_reason(self) -> str:
        return self._startup.reason

    @property
    def armed(self) -> bool | None:
        """From the last autopilot HEARTBEAT; None before the first."""
        return None if self.heartbeat is None else self.heartbeat.armed

    @property
    def offboard(self) -> bool | None:
        return None if self.heartbeat is None else self.heartbeat.offboard

    def fileno(self) -> int:
        return self._sock.fileno()

    @property
    def socket(self) -> socket.socket:
        """The UDP socket the link opened (bound, non-blocking)."""
        sock = self._sock
        if not isinstance(sock, socket.socket):
            raise RuntimeError("the link's datagrams go through a transport; its socket is inside")
        return sock

    def use_transport(self, transport: Transport) -> None:
        """Send and receive through ``transport`` instead of the socket (the radio bridge puts
        its link model and latency stamping there); the transport owns the socket from now on
        and closes it with :meth:`close`."""
        self._sock = transport

    def start_offboard(self, now: float) -> None:
        """Begin the start-up sequence; streams a zero-velocity hold if nothing was commanded."""
        self._startup.start()  # (raises unless IDLE or FAILED)
        self._stamp(now)
        self._startup_base = self.commander.setpoints_sent
        if self.local_position_hz > 0.0:  # the LOCAL_POSITION_NED rate this link needs
            telemetry = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED
            self.send_command(message_interval_command(telemetry, self.local_position_hz), now)
        if self.commander.last_setpoint is None or self.commander.stop_request is not None:
            self.commander.send_stop_setpoint()
            self._note_own_send(now)
        self._service(now)

    def land(self, now: float) -> None:
        """Send MAV_CMD_NAV_LAND (tracked and retried like the start-up commands)."""
        self.send_command(land_command(), now)

    def send_command(self, command: CommandLong, now: float) -> None:
        """Send a tracked COMMAND_LONG; its outcome lands in :attr:`outcomes`."""
        self._stamp(now)
        self._write(self._encoder.encode(self._tracker.submit(command, now)))

    def poll(self, now: float) -> None:
        """Read every waiting datagram and act on it."""
        self._stamp(now)
        for _ in range(_MAX_DATAGRAMS_PER_POLL):
            try:
                data = self._sock.recv(65535)
            except BlockingIOError:
                break
            except OSError:
                self._counts["recv_errors"] += 1
                break
            self._counts["datagrams_received"] += 1
            for record in self._decoder.feed(data):
                self._handle(record, now)
        self._service(now)

    def keepalive(self, now: float) -> None:
        """Keep the setpoint stream at >= ``rate_hz`` (and advance position-mode goals)."""
        self._stamp(now)
        c, last = self.commander, self._last_setpoint_at
        keep = keepalive_action(
            now, last, self._resend_after, stopped=self._stopped(now), integrating=c.integrating
        )
        if keep is KeepAlive.ADVANCE and last is not None:
            c.advance(now - last)
        elif keep is KeepAlive.RESEND:
            c.resend()
        if keep is not KeepAlive.WAIT:
            self._note_own_send(now)
        self._service(now)

    def next_wakeup(self, now: float) -> float:
        """Absolute time [s] by which :meth:`keepalive` / :meth:`poll` should run again."""
        wake = now + 1.0
        if self._last_setpoint_at is not None and not self._stopped(now):
            wake = min(wake, self._last_setpoint_at + self._resend_after)
        deadline = self._tracker.next_deadline()
        if deadline is not None:
            wake = min(wake, deadline)
        return max(wake, now)

    def _stopped(self, now: float) -> bool:
        """The stream ended: ``send_notify_setpoint_stop``'s ``remain_valid`` has run out."""
        return self._stop_at is not None and now >= self._stop_at

    def status_counts(self) -> tuple[int, int, int]:
        """Setpoints sent, COMMAND_ACKs and HEARTBEATs received: a status's counters, without
        building :meth:`stats`."""
        c = self._counts
        return self.commander.setpoints_sent, c["acks_received"], c["heartbeats_received"]

    def stats(self, now: float) -> dict[str, Any]:
        """Link statistics (counts; latencies and ages in seconds, None if not yet known)."""
        lat = self._tracker.latency
        return {
            "state": self.state.value,
            "setpoints_sent": self.commander.setpoints_sent,
            "commands_sent": self._tracker.sent,
            "command_retries": self._tracker.retries,
            **self._counts,
            "acks_unmatched": self._tracker.unmatched_acks,
            "ack_latency_last_s": lat.last,
            "ack_latency_mean_s": lat.mean,
            "ack_latency_max_s": lat.max,
            "bad_data": self._decoder.bad_data,
            "foreign_messages": self._decoder.foreign,
            "ignored_messages": self._decoder.ignored,
            "last_heartbeat_age_s": None if self._hb_at is None else now - self._hb_at,
            "last_telemetry_age_s": None if self._pose_at is None else now - self._pose_at,
        }

    def close(self) -> None:
        self._sock.close()

    def _write(self, frame: bytes) -> None:
        try:
            self._sock.sendto(frame, self.vehicle_addr)
        except OSError:
            self._counts["send_errors"] += 1

    def _stamp(self, now: float) -> None:
        """Date what the Commander did since the last call, conservatively at the previous
        call's time (so the stream is re-sent early rather than late, and stops early)."""
        then = self._prev_now if self._prev_now is not None else now
        sent = self.commander.setpoints_sent
        if sent != self._seen_setpoints:
            # A frame from the API (re)starts or ends position-mode integration.
            self._seen_setpoints = sent
            self._last_setpoint_at = then
        stop = self.commander.stop_request
        if stop is not self._seen_stop:
            self._seen_stop = stop
            self._stop_at = None if stop is None else then + stop.remain_valid_s
        self._prev_now = now

    def _note_own_send(self, now: float) -> None:
        self._seen_setpoints = self.commander.setpoints_sent
        self._last_setpoint_at = now

    def _handle(self, record: Received, now: float) -> None:
        if isinstance(record, Heartbeat):
            if record.is_autopilot:
                self.heartbeat, self._hb_at = record, now
                self._counts["heartbeats_received"] += 1
        elif isinstance(record, CommandAck):
            self._counts["acks_received"] += 1
            if record.target_system not in (0, _SOURCE_SYSTEM):
                self._counts["acks_foreign"] += 1
                return
            outcome = self._tracker.on_ack(record, now)
            if outcome is not None:
                self._on_outcome(outcome, now)
        elif isinstance(record, LocalPosition):
            self.pose, self._pose_at = record, now
            self.commander.observe_position(record.position_enu)
            self._counts["telemetry_received"] += 1
        elif isinstance(record, Attitude):
            self.commander.observe_yaw(record.yaw_enu)
            self._counts["attitude_received"] += 1

    def _on_outcome(self, outcome: CommandOutcome, now: float) -> None:
        self.outcomes[outcome.command] = outcome
        follow_up = self._startup.on_outcome(outcome)
        if follow_up is not None:
            self.send_command(follow_up, now)

    def _service(self, now: float) -> None:
        resend, gave_up = self._tracker.expire(now)
        for command in resend:
            self._write(self._encoder.encode(command))
        for outcome in gave_up:
            self._on_outcome(outcome, now)
        streamed = self.commander.setpoints_sent - self._startup_base
        command = self._startup.on_setpoints(streamed)
        if command is not None:
            self.send_command(command, now)
