"""cflib's ``Commander`` API (0.1.34: names, defaults, units) speaking MAVLink to a PX4-like
vehicle in OFFBOARD mode through one ``send_packet(bytes)`` seam (cflib takes a ``Crazyflie``).

World frame ENU [m, m/s]; ``yaw`` [deg] ccw from east; ``yawrate`` [deg/s] ccw except in the
legacy ``send_setpoint`` (clockwise, as cflib's RPYT decoder); ``roll`` positive right side
down, ``pitch`` positive nose down [deg]; thrust 10001 (idle) .. 60000 (full) maps linearly to
0..1.  ``mode="position"`` (Section VII-B) integrates world velocities into goals
(:meth:`Commander.advance`); ``mode="position_velocity"`` sends each goal, integrated on
:attr:`Commander.clock`, with the velocity fed forward (docs/VEHICLES.md, "Setpoints")."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal, get_args

from radio.mavlink_codec import (
    ATT_MASK_ANGLES_YAW_RATE,
    ATT_MASK_RATES,
    IGNORE_POS,
    MASK_FULL_STATE,
    MASK_HOVER,
    MASK_VELOCITY_YAW_RATE,
    MASK_ZDISTANCE,
    AttitudeTarget,
    Encoder,
    PositionTarget,
    Setpoint,
    Vec3,
    enu_to_ned,
    position_target,
    quaternion_from_euler,
    velocity_target,
    yaw_enu_to_ned,
    yaw_from_quaternion,
)

CommanderMode = Literal["velocity", "position", "position_velocity"]
COMMANDER_MODES: tuple[CommanderMode, ...] = get_args(CommanderMode)

MASK_POSITION_VELOCITY_YAW_RATE = MASK_VELOCITY_YAW_RATE & ~IGNORE_POS
"""Position with velocity feed-forward, steering the yaw rate (1472)."""

GRAVITY = 9.81  # [m/s^2], for the z-distance tilt-to-acceleration map.

THRUST_MIN = 10001
THRUST_MAX = 60000
_UINT32_MAX = 0xFFFFFFFF


@dataclass(frozen=True, slots=True)
class StreamStop:
    """``send_notify_setpoint_stop`` was called: keep re-streaming for ``remain_valid_s`` [s]
    after the call, then stop (PX4 then leaves OFFBOARD after its own timeout)."""

    remain_valid_s: float


def _finite(name: str, value: float) -> float:
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return x


def _vector(name: str, values: Sequence[float], n: int) -> tuple[float, ...]:
    if len(values) != n:
        raise ValueError(f"{name} must have {n} components, got {len(values)}")
    return tuple(_finite(f"{name}[{i}]", v) for i, v in enumerate(values))


def _tilt(name: str, angle_deg: float) -> float:
    a = _finite(name, angle_deg)
    if not -90.0 < a < 90.0:
        raise ValueError(f"{name} must be within (-90, 90) degrees, got {angle_deg!r}")
    return a


def _moved(goal: Vec3, v: Sequence[float], dt: float) -> Vec3:
    """``goal`` [m] moved by velocity ``v`` [m/s] over ``dt`` [s]."""
    return (goal[0] + v[0] * dt, goal[1] + v[1] * dt, goal[2] + v[2] * dt)


def body_to_world(forward: float, left: float, yaw_enu: float) -> tuple[float, float]:
    """A horizontal body vector (forward, left) to ENU (east, north) for heading ``yaw_enu``
    [rad, ccw from east]."""
    c, s = math.cos(yaw_enu), math.sin(yaw_enu)
    return (forward * c - left * s, forward * s + left * c)


def _height_target(
    mask: int, zdistance: float, yawrate: float, **horizontal: Vec3
) -> PositionTarget:
    """A target at absolute height ``zdistance`` [m] turning at ``yawrate`` [deg/s, ccw], with
    the ``horizontal`` velocity or acceleration fields [NED]."""
    yaw_rate = math.radians(_finite("yawrate", yawrate))
    z = enu_to_ned((0.0, 0.0, _finite("zdistance", zdistance)))
    return PositionTarget(mask, position_ned=z, yaw_rate_ned=-yaw_rate, **horizontal)


class Commander:
    """Setpoints with cflib's API, as MAVLink 2 frames handed to ``send_packet``."""

    def __init__(
        self,
        send_packet: Callable[[bytes], object],
        *,
        encoder: Encoder | None = None,
        mode: CommanderMode = "velocity",
        clock: Callable[[], float] | None = None,
    ) -> None:
        if mode not in COMMANDER_MODES:
            raise ValueError(f"mode must be one of {COMMANDER_MODES}, got {mode!r}")
        self._send_packet = send_packet
        self.clock = clock
        """Mission time [s], which ``position_velocity`` integrates on (the link's clock)."""
        self._goal_at = math.nan
        self._encoder = encoder if encoder is not None else Encoder()
        self.mode: CommanderMode = mode
        self._x_mode = False
        self.last_setpoint: Setpoint | None = None
        """The last setpoint sent (what :meth:`resend` sends again)."""
        self.stop_request: StreamStop | None = None
        """Set by ``send_notify_setpoint_stop``; cleared by the next setpoint."""
        self.setpoints_sent = 0  # Setpoint frames handed to ``send_packet`` (including re-streams).
        self._position: Vec3 | None = None
        self.known_yaw = 0.0
        """Last known yaw [rad, ccw from east]: telemetry, else the last commanded one, else 0."""
        self.goal_enu: Vec3 | None = None
        """Position mode: the current goal position [m; ENU], if any."""
        self._goal_yaw = 0.0
        self.integrating = False
        """Position mode is integrating a world velocity (the link must call :meth:`advance`)."""
        self._velocity: Vec3 = (0.0, 0.0, 0.0)
        self._yaw_rate = 0.0

    def observe_position(self, position_enu: Sequence[float]) -> None:
        """Telemetry: the vehicle's position [m; ENU] (anchors the position-mode goal)."""
        self._position = (float(position_enu[0]), float(position_enu[1]), float(position_enu[2]))

    def observe_yaw(self, yaw_enu: float) -> None:
        """Telemetry: the vehicle's yaw [rad, ccw from east] (used by the body-frame setpoints)."""
        self.known_yaw = float(yaw_enu)

    def resend(self) -> bool:
        """Send the last setpoint again (keep-alive); False if there is none.  A
        ``position_velocity`` goal is first moved on to now by the velocity in force."""
        if self.last_setpoint is None:
            return False
        if self._feeding_forward():
            self.last_setpoint = self._goal_target(self._velocity, self._yaw_rate)
        self._transmit(self.last_setpoint)
        return True

    def advance(self, dt: float) -> bool:
        """Position mode: move the goal by the commanded velocity over ``dt`` [s] and send it."""
        if not self.integrating or self.goal_enu is None:
            return False
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"dt must be finite and >= 0, got {dt!r}")
        self.goal_enu = _moved(self.goal_enu, self._velocity, dt)
        self._goal_yaw += self._yaw_rate * dt
        self.last_setpoint = position_target(self.goal_enu, yaw_enu=self._goal_yaw)
        self._transmit(self.last_setpoint)
        return True

    def set_client_xmode(self, enabled: bool) -> None:
        """Enable/disable client-side X-mode: ``send_setpoint`` rotates roll/pitch by 45°
        (as cflib does) before sending."""
        self._x_mode = bool(enabled)

    def send_setpoint(self, roll: float, pitch: float, yawrate: float, thrust: int) -> None:
        """Attitude setpoint -> SET_ATTITUDE_TARGET: roll, pitch [deg], yawrate [deg/s,
        clockwise], thrust 0..0xFFFF; the quaternion's yaw is :attr:`known_yaw`."""
        if thrust > 0xFFFF or thrust < 0:
            raise ValueError("Thrust must be between 0 and 0xFFFF")
        _finite("thrust", thrust)
        roll, pitch = _finite("roll", roll), _finite("pitch", pitch)
        yawrate = _finite("yawrate", yawrate)
        if self._x_mode:
            roll, pitch = 0.707 * (roll - pitch), 0.707 * (roll + pitch)
        fraction = min(1.0, max(0.0, (thrust - THRUST_MIN) / (THRUST_MAX - THRUST_MIN)))
        self._emit(self._attitude(roll, pitch, yawrate, fraction))

    def send_notify_setpoint_stop(self, remain_valid_milliseconds: int = 0) -> None:
        """Stop streaming: the link keeps re-sending the last setpoint for
        ``remain_valid_milliseconds`` [ms] (0..2^32-1), then stops (no MAVLink frame is sent)."""
        if not 0 <= remain_valid_milliseconds <= _UINT32_MAX:
            raise ValueError("remain_valid_milliseconds must be between 0 and 0xFFFFFFFF")
        self.stop_request = StreamStop(remain_valid_milliseconds / 1000.0)

    def send_stop_setpoint(self) -> None:
        """Hold still (not cflib's motor stop): a zero-velocity, zero-yaw-rate
        SET_POSITION_TARGET_LOCAL_NED; in position mode with a goal, a position setpoint at the
        goal instead."""
        if self._feeding_forward():
            self._send_position_velocity((0.0, 0.0, 0.0), 0.0)  # the goal up to now, then held
        elif self.mode != "velocity" and self.goal_enu is not None:
            self._emit(position_target(self.goal_enu, yaw_enu=self._goal_yaw), goal=self.goal_enu)
        else:
            self._emit(velocity_target((0.0, 0.0, 0.0)))

    def send_velocity_world_setpoint(self, vx: float, vy: float, vz: float, yawrate: float) -> None:
        """World velocity [m/s; ENU] and yaw rate [deg/s, ccw] -> velocity-only
        SET_POSITION_TARGET_LOCAL_NED; in position mode, integrated by :meth:`advance` from the
        last observed position (velocity setpoints until one is observed)."""
        v = (_finite("vx", vx), _finite("vy", vy), _finite("vz", vz))
        yaw_rate = math.radians(_finite("yawrate", yawrate))
        if self.mode == "velocity":
            self._emit(velocity_target(v, yaw_rate_enu=yaw_rate))
        elif self.mode == "position_velocity":
            self._send_position_velocity(v, yaw_rate)
        else:
            self._velocity, self._yaw_rate = v, yaw_rate
            resume = not self.integrating or self.stop_request is not None
            if resume and self._anchored(v, yaw_rate):
                target = position_target(self.goal_enu, yaw_enu=self._goal_yaw)
                self._emit(target, goal=self.goal_enu, integrating=True)

    def _send_position_velocity(self, v: Vec3, yaw_rate: float) -> None:
        """``position_velocity``: the goal moved on to now by the previous velocity, sent with
        ``v`` [m/s; ENU] fed forward."""
        if self.clock is None:
            raise ValueError("mode 'position_velocity' needs a clock (Commander.clock)")
        if self._anchored(v, yaw_rate):
            self._goal_target(self._velocity, self._yaw_rate)  # the goal up to now
            self._velocity, self._yaw_rate = v, yaw_rate
            self._emit(self._goal_target(v, yaw_rate), goal=self.goal_enu)

    def _anchored(self, v: Vec3, yaw_rate: float) -> bool:
        """There is a goal to integrate, anchored at the observed position if there was none;
        False (a velocity-only setpoint sent instead) until a position is observed."""
        if self.goal_enu is None:
            if self._position is None:
                self._emit(velocity_target(v, yaw_rate_enu=yaw_rate))
                return False
            self.goal_enu, self._goal_yaw = self._position, self.known_yaw
        return True

    def _feeding_forward(self) -> bool:
        return self.mode == "position_velocity" and self.goal_enu is not None

    def _goal_target(self, v: Vec3, yaw_rate: float) -> PositionTarget:
        """Move the goal by ``v`` [m/s] from its time to now; the goal with ``v`` fed forward."""
        assert self.goal_enu is not None and self.clock is not None
        now = self.clock()
        if now > self._goal_at:  # (False while the goal has no time: NaN)
            self.goal_enu = _moved(self.goal_enu, v, now - self._goal_at)
        self._goal_at = max(now, self._goal_at)  # now if NaN
        return PositionTarget(
            MASK_POSITION_VELOCITY_YAW_RATE,
            enu_to_ned(self.goal_enu),
            enu_to_ned(v),
            yaw_rate_ned=-yaw_rate,
        )

    def send_zdistance_setpoint(
        self, roll: float, pitch: float, yawrate: float, zdistance: float
    ) -> None:
        """Roll/pitch [deg] with absolute height ``zdistance`` [m] and yaw rate [deg/s, ccw]: the
        tilt becomes a horizontal acceleration g tan(angle) (PX4 has no attitude + height)."""
        roll, pitch = _tilt("roll", roll), _tilt("pitch", pitch)
        a_forward = GRAVITY * math.tan(math.radians(pitch))
        a_left = -GRAVITY * math.tan(math.radians(roll))
        a_enu = (*body_to_world(a_forward, a_left, self.known_yaw), 0.0)
        self._emit(_height_target(MASK_ZDISTANCE, zdistance, yawrate, accel_ned=enu_to_ned(a_enu)))

    def send_hover_setpoint(self, vx: float, vy: float, yawrate: float, zdistance: float) -> None:
        """Body-frame velocity (vx forward, vy left [m/s]), yaw rate [deg/s, ccw], absolute
        height ``zdistance`` [m] -> SET_POSITION_TARGET_LOCAL_NED with world velocity (rotated by
        :attr:`known_yaw`, default 0), z position and yaw rate."""
        vx, vy = _finite("vx", vx), _finite("vy", vy)
        v_enu = (*body_to_world(vx, vy, self.known_yaw), 0.0)
        self._emit(_height_target(MASK_HOVER, zdistance, yawrate, velocity_ned=enu_to_ned(v_enu)))

    def send_full_state_setpoint(
        self,
        pos: Sequence[float],
        vel: Sequence[float],
        acc: Sequence[float],
        orientation: Sequence[float],
        rollrate: float,
        pitchrate: float,
        yawrate: float,
    ) -> None:
        """Position [m], velocity [m/s], acceleration [m/s^2] (ENU), orientation quaternion
        [qx, qy, qz, qw] (ENU) and rates [deg/s] -> SET_POSITION_TARGET_LOCAL_NED with every
        field used: yaw from the quaternion, yaw rate [ccw].  MAVLink's position target has no
        roll/pitch rates: ``rollrate`` and ``pitchrate`` are checked and dropped."""
        p, v, a = _vector("pos", pos, 3), _vector("vel", vel, 3), _vector("acc", acc, 3)
        qx, qy, qz, qw = _vector("orientation", orientation, 4)
        if qx * qx + qy * qy + qz * qz + qw * qw == 0.0:
            raise ValueError("orientation must be a non-zero quaternion")
        _finite("rollrate", rollrate)
        _finite("pitchrate", pitchrate)
        yaw_rate = math.radians(_finite("yawrate", yawrate))
        yaw = yaw_from_quaternion(qw, qx, qy, qz)
        self.known_yaw = yaw
        self._emit(
            PositionTarget(
                MASK_FULL_STATE,
                enu_to_ned(p),
                enu_to_ned(v),
                enu_to_ned(a),
                yaw_enu_to_ned(yaw),
                -yaw_rate,
            ),
            goal=(p[0], p[1], p[2]),
            goal_yaw=yaw,
        )

    def send_position_setpoint(self, x: float, y: float, z: float, yaw: float) -> None:
        """Position [m; ENU] and yaw [deg, ccw from east] -> position-only
        SET_POSITION_TARGET_LOCAL_NED (absolute-yaw mask).  Also the position-mode goal."""
        p = (_finite("x", x), _finite("y", y), _finite("z", z))
        yaw_rad = math.radians(_finite("yaw", yaw))
        self.known_yaw = yaw_rad
        self._emit(position_target(p, yaw_enu=yaw_rad), goal=p, goal_yaw=yaw_rad)

    def send_setpoint_manual(
        self, roll: float, pitch: float, yawrate: float, thrust_percentage: float, rate: bool
    ) -> None:
        """Like ``send_setpoint`` with thrust in percent (0..100, same line: 0 % = 10001,
        100 % = 60000).  ``rate`` True: roll/pitch are body rates [deg/s] (SET_ATTITUDE_TARGET
        with the attitude ignored); False: angles [deg] as in ``send_setpoint``."""
        if thrust_percentage > 100 or thrust_percentage < 0:
            raise ValueError("Thrust percentage must be between 0 and 100")
        roll, pitch = _finite("roll", roll), _finite("pitch", pitch)
        yawrate = _finite("yawrate", yawrate)
        thrust = thrust_percentage / 100.0
        if rate:
            rates = (math.radians(roll), math.radians(-pitch), math.radians(yawrate))
            self._emit(AttitudeTarget(ATT_MASK_RATES, body_rates=rates, thrust=thrust))
        else:
            self._emit(self._attitude(roll, pitch, yawrate, thrust))

    def _attitude(self, roll: float, pitch: float, yawrate: float, thrust: float) -> AttitudeTarget:
        q = quaternion_from_euler(
            math.radians(roll), math.radians(-pitch), yaw_enu_to_ned(self.known_yaw)
        )
        return AttitudeTarget(
            ATT_MASK_ANGLES_YAW_RATE,
            q=q,
            body_rates=(0.0, 0.0, math.radians(yawrate)),
            thrust=thrust,
        )

    def _emit(
        self,
        target: Setpoint,
        *,
        goal: Vec3 | None = None,
        goal_yaw: float | None = None,
        integrating: bool = False,
    ) -> None:
        """A new setpoint from the API: record it, resume streaming, send it."""
        self.last_setpoint = target
        self.stop_request = None
        self.integrating = integrating
        if goal != self.goal_enu:  # a goal from elsewhere: integration restarts at its time
            self._goal_at = math.nan
        self.goal_enu = goal
        if goal_yaw is not None:
            self._goal_yaw = goal_yaw
        self._transmit(target)

    def _transmit(self, target: Setpoint) -> None:
        self._send_packet(self._encoder.encode(target))
        self.setpoints_sent += 1
