"""What an emulated vehicle streams, as PX4 does: stream tables, the extra frames, the map
projection of the local frame around a home, and the attitude a multicopter flies at.

**Stream tables** [Hz] by message name: ``"onboard"`` and ``"normal"`` are PX4's defaults for
those MAVLink modes (``src/modules/mavlink/mavlink_main.cpp``; docs/VEHICLES.md); ``"fleet"`` is
what the world's vehicles send: HEARTBEAT and LOCAL_POSITION_NED only (all the radio reads).
GLOBAL_POSITION_INT and HOME_POSITION place the local origin at the ``Home``, projected as PX4's
``MapProjection`` does (azimuthal equidistant, Earth radius 6371 km).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from pymavlink.dialects.v20 import common as mavlink2

from radio.mavlink_codec import VehicleEncoder, quaternion_from_euler
from world.multicopter import G

Vec3 = tuple[float, float, float]

_PX4_RATES = {  # message: (onboard, normal) [Hz]
    "HEARTBEAT": (1.0, 1.0),
    "SYS_STATUS": (5.0, 1.0),
    "EXTENDED_SYS_STATE": (5.0, 1.0),
    "HOME_POSITION": (0.5, 0.5),
    "ATTITUDE": (100.0, 15.0),
    "ATTITUDE_QUATERNION": (50.0, 10.0),
    "GLOBAL_POSITION_INT": (50.0, 5.0),
    "LOCAL_POSITION_NED": (30.0, 1.0),
}

MESSAGE_IDS: Mapping[str, int] = MappingProxyType(
    {name: getattr(mavlink2, f"MAVLINK_MSG_ID_{name}") for name in _PX4_RATES}
)
"""Every message the emulated vehicle can stream (and answer MAV_CMD_REQUEST_MESSAGE with)."""

STREAMS: Mapping[str, Mapping[str, float]] = MappingProxyType(
    {
        "onboard": MappingProxyType({m: hz for m, (hz, _) in _PX4_RATES.items()}),
        "normal": MappingProxyType({m: hz for m, (_, hz) in _PX4_RATES.items()}),
        "fleet": MappingProxyType({"HEARTBEAT": 1.0, "LOCAL_POSITION_NED": 50.0}),
    }
)

EARTH_RADIUS_M = 6371000.0  # PX4's CONSTANTS_RADIUS_OF_EARTH

# What the emulated autopilot reports as present, enabled and healthy in SYS_STATUS: the
# sensors and controllers of a multicopter flying on GPS.  MAVSDK's is_global_position_ok is
# GPS present & enabled & healthy; is_armable is the PREARM_CHECK health bit.
SENSORS = (
    mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink2.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink2.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink2.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink2.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink2.MAV_SYS_STATUS_AHRS
    | mavlink2.MAV_SYS_STATUS_PREARM_CHECK
)

BATTERY_MV = 16200  # no battery is modelled: a full 4S pack, 100 %


def stream_rates(profile: str) -> dict[int, float]:
    """``{message id: rate [Hz]}`` of stream table ``profile``."""
    if profile not in STREAMS:
        raise ValueError(f"stream profile {profile!r}: expected one of {sorted(STREAMS)}")
    return {MESSAGE_IDS[name]: hz for name, hz in STREAMS[profile].items()}


@dataclass(frozen=True, slots=True)
class Home:
    """The local frame's origin on Earth: latitude, longitude [deg], altitude [m AMSL]
    (default: PX4 SITL's, PX4_HOME_LAT / PX4_HOME_LON / PX4_HOME_ALT)."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0

    def __post_init__(self) -> None:
        if not -90.0 < self.lat_deg < 90.0:
            raise ValueError(f"home latitude {self.lat_deg!r}: expected a number in (-90, 90)")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise ValueError(f"home longitude {self.lon_deg!r}: expected a number in [-180, 180]")
        if not math.isfinite(self.alt_m):
            raise ValueError(f"home altitude {self.alt_m!r}: expected a finite number [m]")


def local_to_global(home: Home, north: float, east: float) -> tuple[float, float]:
    """Latitude, longitude [deg] of the point ``north``, ``east`` [m] from ``home``
    (azimuthal equidistant projection, PX4's ``MapProjection::reproject``)."""
    lat0, lon0 = math.radians(home.lat_deg), math.radians(home.lon_deg)
    x, y = north / EARTH_RADIUS_M, east / EARTH_RADIUS_M
    c = math.hypot(x, y)
    if c == 0.0:
        return home.lat_deg, home.lon_deg
    sin_c, cos_c = math.sin(c), math.cos(c)
    lat = math.asin(cos_c * math.sin(lat0) + x * sin_c * math.cos(lat0) / c)
    lon = lon0 + math.atan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c)
    return math.degrees(lat), math.degrees(lon)


def tilt_from_acceleration(a_enu: Vec3) -> tuple[float, float]:
    """Roll, pitch [rad] of a multicopter heading north (yaw 0) whose thrust gives the
    acceleration ``a_enu`` [m/s^2]: thrust = a - g, along the body's -z axis."""
    a_n, a_e, a_d = a_enu[1], a_enu[0], -a_enu[2]
    pitch = math.atan2(-a_n, G - a_d)
    roll = math.atan2(a_e, math.hypot(a_n, G - a_d))
    return roll, pitch


class Px4Encoder(VehicleEncoder):
    """:class:`~radio.mavlink_codec.VehicleEncoder` plus the frames PX4 streams beside
    HEARTBEAT and LOCAL_POSITION_NED; one sequence counter for all of them."""

    def sys_status(self) -> bytes:
        """SYS_STATUS: every sensor present, enabled and healthy; prearm checks pass."""
        return self._sender.frame(
            self._mav.sys_status_encode(
                SENSORS, SENSORS, SENSORS, 200, BATTERY_MV, -1, 100, 0, 0, 0, 0, 0, 0
            )
        )

    def extended_sys_state(self, landed_state: int) -> bytes:
        """EXTENDED_SYS_STATE of a multicopter (MAV_LANDED_STATE ``landed_state``)."""
        vtol = mavlink2.MAV_VTOL_STATE_MC
        return self._sender.frame(self._mav.extended_sys_state_encode(vtol, landed_state))

    def home_position(self, home: Home, time_usec: int) -> bytes:
        """HOME_POSITION: ``home`` at the local origin."""
        lat, lon = round(home.lat_deg * 1e7), round(home.lon_deg * 1e7)
        alt, q = round(home.alt_m * 1e3), [1.0, 0.0, 0.0, 0.0]
        # the local position (0, 0, 0) [m], level, no approach vector
        msg = self._mav.home_position_encode(lat, lon, alt, 0, 0, 0, q, 0, 0, 0, time_usec)
        return self._sender.frame(msg)

    def attitude(self, time_boot_ms: int, roll: float, pitch: float) -> bytes:
        """ATTITUDE [rad] heading north (yaw 0; body rates not modelled: 0)."""
        msg = self._mav.attitude_encode(time_boot_ms, roll, pitch, 0.0, 0.0, 0.0, 0.0)
        return self._sender.frame(msg)

    def attitude_quaternion(self, time_boot_ms: int, roll: float, pitch: float) -> bytes:
        """ATTITUDE_QUATERNION of the same attitude (w, x, y, z)."""
        w, x, y, z = quaternion_from_euler(roll, pitch, 0.0)
        msg = self._mav.attitude_quaternion_encode(time_boot_ms, w, x, y, z, 0.0, 0.0, 0.0)
        return self._sender.frame(msg)

    def global_position(
        self, time_boot_ms: int, home: Home, position_ned: Vec3, velocity_ned: Vec3
    ) -> bytes:
        """GLOBAL_POSITION_INT of the local ``position_ned`` [m] around ``home`` (heading 0)."""
        north, east, down = position_ned
        lat, lon = local_to_global(home, north, east)
        alt_mm, relative_alt_mm = round((home.alt_m - down) * 1e3), round(-down * 1e3)
        vn, ve, vd = (_cm_s(v) for v in velocity_ned)
        msg = self._mav.global_position_int_encode(
            time_boot_ms, round(lat * 1e7), round(lon * 1e7), alt_mm, relative_alt_mm, vn, ve, vd, 0
        )
        return self._sender.frame(msg)


def _cm_s(v: float) -> int:
    """A velocity [m/s] as GLOBAL_POSITION_INT's int16 [cm/s]."""
    return max(-32768, min(32767, round(v * 100.0)))
