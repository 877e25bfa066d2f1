"""MAVLink 2 bytes for the radio and the emulated vehicles (pure: pymavlink's public API only).

:class:`Encoder` / :class:`VehicleEncoder` keep one ``MAVLink`` object per link (sequence
numbers) and refill the messages sent at a rate; :class:`DatagramParser` uses pymavlink's
robust parser so junk is a counted bad-data item, never an exception.  Frames: the world is
ENU, MAVLink LOCAL_NED; only this module converts (x_ned = y_enu, y_ned = x_enu,
z_ned = -z_enu, yaw_ned = pi/2 - yaw_enu).  PX4: ``custom_mode = main << 16 | sub << 24``,
valid only with ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from radio.px4 import Px4MainMode

Vec3 = tuple[float, float, float]


def _ignore(*fields: str) -> int:
    """SET_POSITION_TARGET_LOCAL_NED type_mask ignoring ``fields`` (a set bit: "ignore")."""
    return sum(getattr(mavlink2, f"POSITION_TARGET_TYPEMASK_{f}_IGNORE") for f in fields)


IGNORE_POS = _ignore("X", "Y", "Z")
IGNORE_VEL = _ignore("VX", "VY", "VZ")
IGNORE_ACC = _ignore("AX", "AY", "AZ")
MASK_VELOCITY_YAW_RATE = IGNORE_POS | IGNORE_ACC | _ignore("YAW")
"""Velocity-only target steering the yaw rate (1479)."""
MASK_VELOCITY_YAW = IGNORE_POS | IGNORE_ACC | _ignore("YAW_RATE")
"""Velocity-only target holding an absolute yaw (2503)."""
MASK_POSITION_YAW = IGNORE_VEL | IGNORE_ACC | _ignore("YAW_RATE")
"""Position-only target with an absolute yaw (2552)."""
MASK_POSITION_YAW_RATE = IGNORE_VEL | IGNORE_ACC | _ignore("YAW")
"""Position-only target steering the yaw rate (1528)."""
MASK_HOVER = IGNORE_ACC | _ignore("X", "Y", "VZ", "YAW")
"""Horizontal velocity, absolute height (z position), yaw rate (1507)."""
MASK_ZDISTANCE = IGNORE_VEL | _ignore("X", "Y", "AZ", "YAW")
"""Horizontal acceleration, absolute height (z position), yaw rate (1339)."""
MASK_FULL_STATE = 0  # Position, velocity, acceleration, yaw and yaw rate all used.

# SET_ATTITUDE_TARGET type_mask.
ATT_MASK_ANGLES_YAW_RATE = (
    mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
)
"""Attitude quaternion plus body yaw-rate feed-forward, thrust."""
ATT_MASK_RATES = mavlink2.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # Body rates and thrust only.


def wrap_pi(angle: float) -> float:
    """Angle [rad] wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def enu_to_ned(v: Sequence[float]) -> Vec3:
    """A position/velocity/acceleration from ENU to NED (x_ned = y_enu, ...)."""
    return (float(v[1]), float(v[0]), -float(v[2]))


ned_to_enu = enu_to_ned  # A vector from NED to ENU: the same swap (an involution).


def yaw_enu_to_ned(yaw_enu: float) -> float:
    """Yaw [rad, ccw from east] to NED yaw [rad, cw from north], wrapped to [-pi, pi)."""
    return wrap_pi(0.5 * math.pi - yaw_enu)


yaw_ned_to_enu = yaw_enu_to_ned
"""NED yaw [rad, cw from north] to ENU yaw: the same map (an involution)."""


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    """Quaternion (w, x, y, z) of the ZYX Euler angles [rad] (MAVLink's convention)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def yaw_from_quaternion(w: float, x: float, y: float, z: float) -> float:
    """Yaw [rad] (rotation about the frame's z axis) of a quaternion (ZYX convention)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass(frozen=True, slots=True)
class PositionTarget:
    """SET_POSITION_TARGET_LOCAL_NED contents [m, m/s, m/s^2, rad, rad/s; LOCAL_NED]."""

    type_mask: int
    position_ned: Vec3 = (0.0, 0.0, 0.0)
    velocity_ned: Vec3 = (0.0, 0.0, 0.0)
    accel_ned: Vec3 = (0.0, 0.0, 0.0)
    yaw_ned: float = 0.0
    yaw_rate_ned: float = 0.0


@dataclass(frozen=True, slots=True)
class AttitudeTarget:
    """SET_ATTITUDE_TARGET contents: attitude ``q`` (w, x, y, z; FRD body to NED), body rates
    [rad/s; FRD], normalised thrust [0..1]."""

    type_mask: int
    q: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)
    body_rates: Vec3 = (0.0, 0.0, 0.0)
    thrust: float = 0.0


@dataclass(frozen=True, slots=True)
class CommandLong:
    """COMMAND_LONG contents: ``params`` are param1.. (those left out are 0);
    ``confirmation`` counts retransmissions (0 = first)."""

    command: int
    params: tuple[float, ...]
    confirmation: int = 0

    def retry(self) -> CommandLong:
        """The same command as a retransmission (confirmation + 1, at most 255)."""
        return CommandLong(self.command, self.params, min(self.confirmation + 1, 255))


Setpoint = PositionTarget | AttitudeTarget


def velocity_target(
    velocity_enu: Sequence[float], *, yaw_rate_enu: float = 0.0, yaw_enu: float | None = None
) -> PositionTarget:
    """Velocity-only target [m/s; ENU in]; yaw rate [rad/s, ccw] or, if given, absolute yaw."""
    v = enu_to_ned(velocity_enu)
    if yaw_enu is None:
        return PositionTarget(MASK_VELOCITY_YAW_RATE, velocity_ned=v, yaw_rate_ned=-yaw_rate_enu)
    return PositionTarget(MASK_VELOCITY_YAW, velocity_ned=v, yaw_ned=yaw_enu_to_ned(yaw_enu))


def position_target(
    position_enu: Sequence[float], *, yaw_enu: float = 0.0, yaw_rate_enu: float | None = None
) -> PositionTarget:
    """Position-only target [m; ENU in] with absolute yaw [rad, ccw from east] or, if given, a
    yaw rate [rad/s, ccw] instead."""
    p = enu_to_ned(position_enu)
    if yaw_rate_enu is None:
        return PositionTarget(MASK_POSITION_YAW, position_ned=p, yaw_ned=yaw_enu_to_ned(yaw_enu))
    return PositionTarget(MASK_POSITION_YAW_RATE, position_ned=p, yaw_rate_ned=-yaw_rate_enu)


def arm_command(arm: bool, *, force: bool = False) -> CommandLong:
    """MAV_CMD_COMPONENT_ARM_DISARM; ``force`` skips PX4's checks (magic 21196)."""
    p2 = 21196.0 if force else 0.0
    return CommandLong(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1.0 if arm else 0.0, p2))


def set_mode_command(main_mode: int = Px4MainMode.OFFBOARD, sub_mode: int = 0) -> CommandLong:
    """MAV_CMD_DO_SET_MODE with a PX4 custom main/sub mode (default OFFBOARD = 6)."""
    base = float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    return CommandLong(mavlink2.MAV_CMD_DO_SET_MODE, (base, float(main_mode), float(sub_mode)))


def message_interval_command(message_id: int, rate_hz: float) -> CommandLong:
    """MAV_CMD_SET_MESSAGE_INTERVAL: stream message ``message_id`` at ``rate_hz`` (> 0)."""
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise ValueError(f"rate_hz must be a number > 0, got {rate_hz!r}")
    return CommandLong(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, (float(message_id), 1e6 / rate_hz))


def land_command() -> CommandLong:
    """MAV_CMD_NAV_LAND at the current position, keeping the current heading (yaw NaN)."""
    return CommandLong(mavlink2.MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, math.nan))


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """HEARTBEAT from ``system``/``component``, mode in PX4's encoding."""

    system: int
    component: int
    mav_type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def custom_mode_enabled(self) -> bool:
        return bool(self.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)

    @property
    def main_mode(self) -> int:
        """PX4 main mode (bits 16..23 of custom_mode); 0 without the custom-mode flag."""
        return (self.custom_mode >> 16) & 0xFF if self.custom_mode_enabled else 0

    @property
    def sub_mode(self) -> int:
        """PX4 sub mode (bits 24..31 of custom_mode); 0 without the custom-mode flag."""
        return (self.custom_mode >> 24) & 0xFF if self.custom_mode_enabled else 0

    @property
    def offboard(self) -> bool:
        return self.main_mode == Px4MainMode.OFFBOARD

    @property
    def is_autopilot(self) -> bool:
        """False for ground stations and other non-autopilot components."""
        return self.autopilot != mavlink2.MAV_AUTOPILOT_INVALID


@dataclass(frozen=True, slots=True)
class CommandAck:
    """COMMAND_ACK; ``target_system`` 0 means "not stated" (MAVLink 1 senders)."""

    system: int
    command: int
    result: int
    target_system: int
    target_component: int

    @property
    def accepted(self) -> bool:
        return self.result == mavlink2.MAV_RESULT_ACCEPTED


@dataclass(frozen=True, slots=True)
class LocalPosition:
    """LOCAL_POSITION_NED converted to ENU: position [m], velocity [m/s], vehicle boot time [s]."""

    system: int
    time_boot_s: float
    position_enu: Vec3
    velocity_enu: Vec3


@dataclass(frozen=True, slots=True)
class Attitude:
    """ATTITUDE: roll, pitch [rad; FRD] and yaw [rad, ccw from east; ENU]."""

    system: int
    roll: float
    pitch: float
    yaw_enu: float


Received = Heartbeat | CommandAck | LocalPosition | Attitude


def _checked_ids(**ids: int) -> None:
    for name, value in ids.items():
        if not 0 <= value <= 255:
            raise ValueError(f"{name} must be in 0..255, got {value}")


class _Sender:
    """One link's ``MAVLink`` object, writing into this in-memory "file": ``frame(msg)`` is the
    frame ``MAVLink.send`` writes (this link's next sequence number and ids)."""

    def __init__(self, system: int, component: int) -> None:
        self._frame = b""
        self.mav = mavlink2.MAVLink(self, srcSystem=system, srcComponent=component)

    def write(self, data: bytes) -> None:
        self._frame = bytes(data)

    def frame(self, msg: mavlink2.MAVLink_message) -> bytes:
        self.mav.send(msg)
        return self._frame


class Encoder:
    """Turns records into MAVLink 2 frames; owns the outgoing sequence number."""

    def __init__(
        self,
        *,
        target_system: int = 1,
        target_component: int = mavlink2.MAV_COMP_ID_AUTOPILOT1,
        source_system: int = 255,
        source_component: int = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER,
    ) -> None:
        _checked_ids(
            target_system=target_system,
            target_component=target_component,
            source_system=source_system,
            source_component=source_component,
        )
        self.target_system = target_system
        self.target_component = target_component
        self._sender = _Sender(source_system, source_component)
        self._mav = self._sender.mav
        self._position_target = self._mav.set_position_target_local_ned_encode(
            0, target_system, target_component, mavlink2.MAV_FRAME_LOCAL_NED, 0, *[0.0] * 11
        )

    def encode(self, item: PositionTarget | AttitudeTarget | CommandLong) -> bytes:
        """One MAVLink 2 frame for ``item``."""
        ts, tc = self.target_system, self.target_component
        msg: mavlink2.MAVLink_message
        if isinstance(item, PositionTarget):
            msg = self._position_target
            msg.target_system, msg.target_component = ts, tc
            msg.type_mask = item.type_mask
            msg.x, msg.y, msg.z = item.position_ned
            msg.vx, msg.vy, msg.vz = item.velocity_ned
            msg.afx, msg.afy, msg.afz = item.accel_ned
            msg.yaw, msg.yaw_rate = item.yaw_ned, item.yaw_rate_ned
        elif isinstance(item, AttitudeTarget):
            msg = self._mav.set_attitude_target_encode(
                0, ts, tc, item.type_mask, list(item.q), *item.body_rates, item.thrust
            )
        elif isinstance(item, CommandLong):
            params = (*item.params, *(0.0,) * (7 - len(item.params)))
            msg = self._mav.command_long_encode(ts, tc, item.command, item.confirmation, *params)
        else:
            raise TypeError(f"cannot encode {type(item).__name__}")
        return self._sender.frame(msg)


class VehicleEncoder:
    """A PX4 quadrotor's frames (system ``system``, component ``component``): HEARTBEAT,
    LOCAL_POSITION_NED (one message object, refilled: it is sent at 50 Hz) and COMMAND_ACK."""

    def __init__(self, system: int, component: int = mavlink2.MAV_COMP_ID_AUTOPILOT1) -> None:
        _checked_ids(system=system, component=component)
        self._sender = _Sender(system, component)
        self._mav = self._sender.mav
        self._position = self._mav.local_position_ned_encode(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def heartbeat(self, base_mode: int, custom_mode: int, system_status: int) -> bytes:
        """HEARTBEAT of a PX4 quadrotor in ``base_mode`` / ``custom_mode`` (PX4's encoding)."""
        quadrotor, px4 = mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4
        msg = self._mav.heartbeat_encode(quadrotor, px4, base_mode, custom_mode, system_status, 3)
        return self._sender.frame(msg)

    def local_position(self, time_boot_ms: int, position_ned: Vec3, velocity_ned: Vec3) -> bytes:
        """LOCAL_POSITION_NED [ms since boot; m, m/s; LOCAL_NED]."""
        msg = self._position
        msg.time_boot_ms = time_boot_ms
        msg.x, msg.y, msg.z = position_ned
        msg.vx, msg.vy, msg.vz = velocity_ned
        return self._sender.frame(msg)

    def command_ack(
        self, command: int, result: int, target_system: int, target_component: int
    ) -> bytes:
        """COMMAND_ACK of ``command`` with MAV_RESULT ``result`` to its sender."""
        return self._sender.frame(
            self._mav.command_ack_encode(command, result, 0, 0, target_system, target_component)
        )


class DatagramParser:
    """Frames whole datagrams (MAVLink over UDP) with one pymavlink parser in robust mode:
    ``parse`` gives ``(messages, bad, unknown)``; a truncated tail is one bad item, never
    swallowing the next datagram."""

    def __init__(self) -> None:
        self._mav = self._new()

    @staticmethod
    def _new() -> mavlink2.MAVLink:
        mav = mavlink2.MAVLink(None)
        mav.robust_parsing = True
        return mav

    def parse(self, datagram: bytes) -> tuple[list[mavlink2.MAVLink_message], int, int]:
        try:
            parsed = self._mav.parse_buffer(datagram) or []
        except Exception:  # junk from the wire must never crash a service: count it instead
            self._mav = self._new()
            return [], 1, 0
        good: list[mavlink2.MAVLink_message] = []
        bad = unknown = 0
        for msg in parsed:
            if isinstance(msg, mavlink2.MAVLink_bad_data):
                bad += 1
            elif isinstance(msg, mavlink2.MAVLink_unknown):
                unknown += 1
            else:
                good.append(msg)
        if self._mav.buf_len() > 0:
            bad += 1
            self._mav = self._new()
        return good, bad, unknown


class Decoder:
    """Turns received datagrams into :data:`Received` records; counts what it drops."""

    def __init__(self, system: int | None = None) -> None:
        self.system = system
        self.messages = 0
        self.bad_data = 0
        self.foreign = 0
        self.ignored = 0
        self._parser = DatagramParser()

    def feed(self, datagram: bytes) -> list[Received]:
        """Decode one datagram; never raises on malformed input."""
        out: list[Received] = []
        msgs, bad, unknown = self._parser.parse(datagram)
        self.bad_data += bad
        self.ignored += unknown
        for msg in msgs:
            if self.system is not None and msg.get_srcSystem() != self.system:
                self.foreign += 1
            elif (record := self._convert(msg)) is None:
                self.ignored += 1
            elif not _finite(record):
                self.bad_data += 1
            else:
                self.messages += 1
                out.append(record)
        return out

    @staticmethod
    def _convert(msg: mavlink2.MAVLink_message) -> Received | None:
        mid, sysid = msg.get_msgId(), msg.get_srcSystem()
        if mid == mavlink2.MAVLINK_MSG_ID_HEARTBEAT:
            return Heartbeat(
                sysid,
                msg.get_srcComponent(),
                msg.type,
                msg.autopilot,
                msg.base_mode,
                msg.custom_mode,
                msg.system_status,
            )
        if mid == mavlink2.MAVLINK_MSG_ID_COMMAND_ACK:
            return CommandAck(
                sysid, msg.command, msg.result, msg.target_system, msg.target_component
            )
        if mid == mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            position, velocity = (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz)
            return LocalPosition(
                sysid, msg.time_boot_ms / 1000.0, ned_to_enu(position), ned_to_enu(velocity)
            )
        if mid == mavlink2.MAVLINK_MSG_ID_ATTITUDE:
            return Attitude(sysid, msg.roll, msg.pitch, yaw_ned_to_enu(msg.yaw))
        return None


def _finite(record: Received) -> bool:
    """No telemetry field is NaN or infinite (else the record is dropped as bad data)."""
    if isinstance(record, LocalPosition):
        return all(map(math.isfinite, (*record.position_enu, *record.velocity_enu)))
    if isinstance(record, Attitude):
        return all(map(math.isfinite, (record.roll, record.pitch, record.yaw_enu)))
    return True
