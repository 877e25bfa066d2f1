"""One emulated PX4-like vehicle behind a real MAVLink 2 UDP endpoint (thin I/O shell).

The logic is :mod:`world.offboard` and :mod:`world.vehicle`; frames come from
:mod:`radio.mavlink_codec` and :mod:`world.px4_telemetry`.  Each loop cycle calls
:meth:`MavlinkVehicle.poll`, :meth:`~MavlinkVehicle.step` and
:meth:`~MavlinkVehicle.send_telemetry`, which streams a table of messages at their rates
(MAV_CMD_SET_MESSAGE_INTERVAL changes one, MAV_CMD_REQUEST_MESSAGE sends one once).  Telemetry
goes to ``peer``: given (a vehicle that sends first, as PX4 SITL does), else whoever last sent
a valid packet, who also gets the replies; junk is counted and dropped."""

from __future__ import annotations

import math
import select
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from radio.mavlink_codec import (
    IGNORE_ACC,
    IGNORE_POS,
    IGNORE_VEL,
    DatagramParser,
    enu_to_ned,
    ned_to_enu,
)
from radio.transport import bind_udp
from world import frames, vehicle
from world import px4_telemetry as px4
from world.offboard import (
    Arm,
    Command,
    Disarm,
    Land,
    LandDetected,
    Latch,
    MavResult,
    OffboardSetpoint,
    OffboardState,
    Phase,
    SetMode,
    SetpointReceived,
    Tick,
    guidance,
    handle,
    tick_due,
    vehicle_setpoint,
)
from world.wind import Wind

UDP_MAX_DATAGRAM = 65535
MAX_DATAGRAMS_PER_POLL = 256

_SETPOINT_FIELDS = {  # the fields each supported type mask carries (yaw bits are not looked at)
    IGNORE_POS | IGNORE_ACC: ("vx", "vy", "vz"),
    IGNORE_VEL | IGNORE_ACC: ("x", "y", "z"),
    IGNORE_ACC: ("x", "y", "z", "vx", "vy", "vz"),  # velocity fed forward
}

_HEARTBEAT = mavlink2.MAVLINK_MSG_ID_HEARTBEAT
_LOCAL_POSITION = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED


def decode_setpoint(msg: Any) -> OffboardSetpoint | None:
    """SET_POSITION_TARGET_LOCAL_NED -> world ENU setpoint, or None if we do not support it."""
    names = _SETPOINT_FIELDS.get(msg.type_mask & (IGNORE_POS | IGNORE_VEL | IGNORE_ACC))
    if msg.coordinate_frame != mavlink2.MAV_FRAME_LOCAL_NED or names is None:
        return None
    ned = [getattr(msg, name) for name in names]
    if not all(math.isfinite(c) for c in ned):
        return None
    if names[0] == "vx":
        return vehicle.VelocitySetpoint(ned_to_enu(ned))
    if len(ned) == 6:
        return vehicle.PositionSetpoint(ned_to_enu(ned), ned_to_enu(ned[3:]))
    return vehicle.PositionSetpoint(ned_to_enu(ned))


def decode_command(msg: Any, t: float) -> Command | MavResult:
    """COMMAND_LONG -> machine command, or the MAV_RESULT to answer at the boundary (DO_SET_MODE
    needs the custom-mode flag; unknown commands are UNSUPPORTED)."""
    if msg.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
        return {1.0: Arm(t), 0.0: Disarm(t)}.get(msg.param1, MavResult.DENIED)
    if msg.command == mavlink2.MAV_CMD_DO_SET_MODE:
        if not all(math.isfinite(p) for p in (msg.param1, msg.param2, msg.param3)):
            return MavResult.DENIED
        if not int(msg.param1) & frames.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return MavResult.DENIED
        return SetMode(t, round(msg.param2), round(msg.param3))
    if msg.command == mavlink2.MAV_CMD_NAV_LAND:
        return Land(t)
    return MavResult.UNSUPPORTED


def parse_datagram(data: bytes, parser: DatagramParser | None = None) -> tuple[list[Any], int, int]:
    """Parse one UDP datagram: ``(messages, bad_data_count, unknown_count)``."""
    return (parser or DatagramParser()).parse(data)


_COUNTER_NAMES = (
    "rx_datagrams",  # datagrams read
    "rx_packets",  # valid MAVLink messages decoded
    "bad_data",  # junk: bad prefix, bad CRC, truncated frame, ...
    "unknown_packets",  # well-framed messages of ids outside the common dialect
    "rx_errors",  # socket errors while reading
    "other_sysid",  # messages addressed to another system id, ignored
    "unhandled",  # valid messages of types we do not act on (HEARTBEAT of the GCS, ...)
    "setpoints_rejected",  # SET_POSITION_TARGET_LOCAL_NED with an unsupported frame/mask/value
    "commands",  # COMMAND_LONG addressed to us
    "commands_denied",  # of which acked with a result other than ACCEPTED
    "acks_sent",
    "heartbeats_sent",
    "positions_sent",  # LOCAL_POSITION_NED
    "status_sent",  # every other streamed or requested message
    "telemetry_sent",  # heartbeats_sent + positions_sent + status_sent
    "tx_errors",  # socket errors while sending
)
_MACHINE_COUNTERS = ("setpoints", "watchdog_holds", "watchdog_lands")
_SENT_COUNTER = {_HEARTBEAT: "heartbeats_sent", _LOCAL_POSITION: "positions_sent"}


class MavlinkVehicle:
    """An emulated PX4 vehicle with system id ``sysid`` on UDP ``host:port`` (0: ephemeral);
    times ``t`` [s] on the caller's clock, ``time_boot_ms`` from the first one.
    ``streams``: ``{message id: rate [Hz]}`` (:func:`world.px4_telemetry.stream_rates`;
    default: the "fleet" table); ``peer``: where to send before anyone has sent to us;
    ``wind``: the multicopter's; ``home``: the local origin on Earth."""

    def __init__(
        self,
        sysid: int,
        port: int,
        model_params: vehicle.VehicleParams,
        initial_state: vehicle.VehicleState,
        host: str = "127.0.0.1",
        *,
        streams: Mapping[int, float] | None = None,
        peer: tuple[str, int] | None = None,
        wind: Wind | None = None,
        home: px4.Home | None = None,
    ) -> None:
        if not 1 <= sysid <= 255:
            raise ValueError(f"sysid must be in 1..255, got {sysid!r}")
        streams = px4.stream_rates("fleet") if streams is None else streams
        if not all(hz > 0 for hz in streams.values()):
            raise ValueError(f"telemetry rates must be > 0 Hz, got {dict(streams)}")
        unknown = set(streams) - set(px4.MESSAGE_IDS.values())
        if unknown:
            raise ValueError(f"streams {sorted(unknown)}: not among {dict(px4.MESSAGE_IDS)}")
        self.sysid = sysid
        self._params = model_params
        self.state = initial_state  # Current kinematic state [world ENU].
        self.offboard = OffboardState()  # Current state of the mode / watchdog machine.
        self._latch: Latch | None = None
        self._derived_from: OffboardState | None = None  # see _follow_machine
        self._tick_due = 0.0
        self._setpoint: vehicle.Setpoint = vehicle.IdleSetpoint()
        self._t_boot: float | None = None
        # per streamed message id: its default period, its period now and when it is next due
        self._default_period = {m: 1.0 / hz for m, hz in streams.items()}
        self._period = dict(self._default_period)
        self._next_due: dict[int, float | None] = dict.fromkeys(self._period)
        self._wind = wind
        self.home = home or px4.Home()
        self.peer: tuple[str, int] | None = peer
        """Where telemetry goes: ``peer`` as given, then the last sender of a valid packet."""
        self._counts = dict.fromkeys(_COUNTER_NAMES, 0)
        self._encoder = px4.Px4Encoder(sysid)
        self._parser = DatagramParser()
        self._sock = bind_udp(host, port)
        self.host, self.port = self._sock.getsockname()[:2]

    def fileno(self) -> int:
        """The socket's descriptor, for ``select()`` over many vehicles."""
        return self._sock.fileno()

    def close(self) -> None:
        self._sock.close()

    def counters(self) -> dict[str, int]:
        """Shell counters plus the machine's (setpoints, watchdog_holds, watchdog_lands)."""
        c = self.offboard.counters
        return {**self._counts, **{name: getattr(c, name) for name in _MACHINE_COUNTERS}}

    def poll(self, t: float) -> int:
        """Read and handle every pending datagram at time ``t`` [s]; returns how many."""
        self._boot(t)
        n = 0
        while n < MAX_DATAGRAMS_PER_POLL:
            try:
                data, addr = self._sock.recvfrom(UDP_MAX_DATAGRAM)
            except BlockingIOError:
                break
            except OSError:
                self._counts["rx_errors"] += 1
                break
            n += 1
            self._counts["rx_datagrams"] += 1
            messages, bad, unknown = self._parser.parse(data)
            self._counts["bad_data"] += bad
            self._counts["unknown_packets"] += unknown
            if messages:
                self.peer = (addr[0], addr[1])
            for msg in messages:
                self._counts["rx_packets"] += 1
                self._on_message(msg, t, addr)
        return n

    def step(self, t: float, dt: float) -> None:
        """Run the watchdog at ``t`` [s] and advance the dynamics from ``t`` to ``t + dt``."""
        self._boot(t)
        self._follow_machine()
        if t >= self._tick_due:
            self._handle(Tick(t))
            self._follow_machine()
        wind = self._wind.step(dt) if self._wind is not None else (0.0, 0.0, 0.0)
        self.state = vehicle.step(self.state, self._setpoint, dt, self._params, wind)
        if self.offboard.phase is Phase.LANDING and vehicle.is_landed(self.state):
            self._handle(LandDetected(t + dt))

    def send_telemetry(self, t: float) -> None:
        """Send each streamed message that is due at ``t`` [s] to the peer."""
        self._boot(t)
        if self.peer is None:
            return
        for msg_id, due in self._next_due.items():
            if due is None or t >= due:
                self._next_due[msg_id] = _next_due(due, self._period[msg_id], t)
                self._send_message(msg_id, t, self.peer)

    def _follow_machine(self) -> None:
        """The first time a Tick can change the machine's state, and the setpoint that state
        asks for: derived once per state (immutable, compared by identity)."""
        if self.offboard is not self._derived_from:
            self._derived_from = sm = self.offboard
            self._tick_due = tick_due(sm)
            self._setpoint, self._latch = vehicle_setpoint(guidance(sm), self.state, self._latch)

    def _handle(self, event: Any) -> MavResult | None:
        self.offboard, ack = handle(self.offboard, event)
        return ack

    def _boot(self, t: float) -> None:
        if self._t_boot is None:
            self._t_boot = t

    def _on_message(self, msg: Any, t: float, addr: tuple[str, int]) -> None:
        msg_id = msg.get_msgId()
        if msg_id == mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            if self._for_us(msg):
                sp = decode_setpoint(msg)
                if sp is None:
                    self._counts["setpoints_rejected"] += 1
                else:
                    self._handle(SetpointReceived(t, sp))
        elif msg_id == mavlink2.MAVLINK_MSG_ID_COMMAND_LONG:
            if self._for_us(msg):
                self._on_command(msg, t, addr)
        else:
            self._counts["unhandled"] += 1

    def _on_command(self, msg: Any, t: float, addr: tuple[str, int]) -> None:
        """Answer a COMMAND_LONG with its COMMAND_ACK (then any message it requested)."""
        self._counts["commands"] += 1
        requested = None  # MAV_CMD_REQUEST_MESSAGE: a message we make, sent once after the ack
        if msg.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            decoded: Command | MavResult = self._set_message_interval(msg.param1, msg.param2)
        elif msg.command == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            requested = _known_message(msg.param1)
            decoded = MavResult.DENIED if requested is None else MavResult.ACCEPTED
        else:
            decoded = decode_command(msg, t)
        result = decoded if isinstance(decoded, MavResult) else self._handle(decoded)
        if result is not MavResult.ACCEPTED:
            self._counts["commands_denied"] += 1
        reply = self._encoder.command_ack(
            msg.command, int(result), msg.get_srcSystem(), msg.get_srcComponent()
        )
        if self._send(reply, addr):
            self._counts["acks_sent"] += 1
        if requested is not None:
            self._send_message(requested, t, addr)

    def _set_message_interval(self, message_id: float, interval_us: float) -> MavResult:
        """MAV_CMD_SET_MESSAGE_INTERVAL for a message of :data:`world.px4_telemetry.MESSAGE_IDS`:
        ``interval_us`` > 0 sets the period, 0 restores the default rate (not streamed if it has
        none), -1 stops it (as PX4 does).  Another message, or another interval: DENIED."""
        msg_id = _known_message(message_id)
        if msg_id is None:
            return MavResult.DENIED
        if interval_us == 0.0:
            period = self._default_period.get(msg_id, math.inf)
        elif interval_us == -1.0:
            period = math.inf
        elif math.isfinite(interval_us) and interval_us >= 1.0:
            period = interval_us * 1e-6
        else:
            return MavResult.DENIED
        self._period[msg_id] = period
        # the new rate from the next telemetry turn on (stopped: none)
        self._next_due[msg_id] = None if math.isfinite(period) else math.inf
        return MavResult.ACCEPTED

    def _for_us(self, msg: Any) -> bool:
        if msg.target_system in (0, self.sysid):
            return True
        self._counts["other_sysid"] += 1
        return False

    def _send_message(self, msg_id: int, t: float, addr: tuple[str, int]) -> None:
        if self._send(self._frame(msg_id, t), addr):
            self._counts[_SENT_COUNTER.get(msg_id, "status_sent")] += 1
            self._counts["telemetry_sent"] += 1

    def _frame(self, msg_id: int, t: float) -> bytes:
        """The frame of message ``msg_id`` for the state at ``t`` [s]."""
        enc, ms = self._encoder, self._time_boot_ms(t)
        position, velocity = enu_to_ned(self.state.position), enu_to_ned(self.state.velocity)
        if msg_id == _HEARTBEAT:
            main_mode, sub_mode = self.offboard.reported_mode.value
            armed = self.offboard.armed
            return enc.heartbeat(
                frames.encode_base_mode(armed, main_mode),
                frames.encode_custom_mode(main_mode, sub_mode),
                mavlink2.MAV_STATE_ACTIVE if armed else mavlink2.MAV_STATE_STANDBY,
            )
        if msg_id == _LOCAL_POSITION:
            return enc.local_position(ms, position, velocity)
        if msg_id == mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return enc.global_position(ms, self.home, position, velocity)
        if msg_id == mavlink2.MAVLINK_MSG_ID_SYS_STATUS:
            return enc.sys_status()
        if msg_id == mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return enc.extended_sys_state(self._landed_state())
        if msg_id == mavlink2.MAVLINK_MSG_ID_HOME_POSITION:
            return enc.home_position(self.home, ms * 1000)
        loop = self.state.loop  # the multicopter's thrust; the point models fly level
        thrust = loop.a_cmd if loop is not None else (0.0, 0.0, 0.0)
        roll, pitch = px4.tilt_from_acceleration(thrust)
        if msg_id == mavlink2.MAVLINK_MSG_ID_ATTITUDE:
            return enc.attitude(ms, roll, pitch)
        if msg_id == mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            return enc.attitude_quaternion(ms, roll, pitch)
        raise ValueError(f"message id {msg_id} is not one the vehicle makes")

    def _time_boot_ms(self, t: float) -> int:
        assert self._t_boot is not None
        return int(max(0.0, t - self._t_boot) * 1000.0) & 0xFFFFFFFF

    def _landed_state(self) -> int:
        """MAV_LANDED_STATE: landing, on the ground (landed or disarmed), else in the air."""
        if self.offboard.phase is Phase.LANDING:
            return int(mavlink2.MAV_LANDED_STATE_LANDING)
        if not self.offboard.armed or vehicle.is_landed(self.state):
            return int(mavlink2.MAV_LANDED_STATE_ON_GROUND)
        return int(mavlink2.MAV_LANDED_STATE_IN_AIR)

    def _send(self, frame: bytes, addr: tuple[str, int]) -> bool:
        """Send one frame (made with this vehicle's next sequence number)."""
        try:
            self._sock.sendto(frame, addr)
        except OSError:
            self._counts["tx_errors"] += 1
            return False
        return True


def _known_message(message_id: float) -> int | None:
    """The id of a message the vehicle makes (``px4.MESSAGE_IDS``), else None."""
    msg_id = round(message_id) if math.isfinite(message_id) else -1
    return msg_id if msg_id in px4.MESSAGE_IDS.values() else None


def _next_due(previous: float | None, period: float, t: float) -> float:
    """Next send time: keep the cadence, but never queue a burst after a stall."""
    nxt = t + period if previous is None else previous + period
    return nxt if nxt > t else t + period


MAX_CATCHUP_STEPS = 50


def run_vehicles(
    vehicles: Sequence[MavlinkVehicle],
    rate_hz: float,
    stop_event: threading.Event,
    clock: Callable[[], float] = time.monotonic,
) -> None:
    """Drive ``vehicles`` at ``rate_hz`` on the wall clock until ``stop_event`` is set; a stall
    beyond ``MAX_CATCHUP_STEPS`` steps is dropped, not replayed."""
    if not rate_hz > 0:
        raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
    dt = 1.0 / rate_hz
    t_step = clock()
    while not stop_event.is_set():
        now = clock()
        if now < t_step:
            readable, _, _ = select.select(list(vehicles), [], [], t_step - now)
            now = clock()
            for v in readable:
                v.poll(now)
            continue
        for v in vehicles:
            v.poll(now)
        steps = 0
        while t_step <= now and steps < MAX_CATCHUP_STEPS:
            for v in vehicles:
                v.step(t_step, dt)
            t_step += dt
            steps += 1
        if t_step <= now:
            t_step = now + dt
        for v in vehicles:
            v.send_telemetry(now)
