"""radio.commander: cflib's API (checked against cflib itself), units and frames on the wire."""

from __future__ import annotations

import inspect
import math

import pytest
from cflib.crazyflie.commander import Commander as CflibCommander
from pymavlink.dialects.v20 import common as mavlink2

from radio import mavlink_codec as codec
from radio.commander import GRAVITY, Commander, StreamStop

HALF_PI = 0.5 * math.pi


class Wire:
    """The ``send_packet`` seam: collects frames, decodes them with an independent parser."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def __call__(self, frame: bytes) -> None:
        self.frames.append(frame)

    def messages(self) -> list[mavlink2.MAVLink_message]:
        mav = mavlink2.MAVLink(None)
        out: list[mavlink2.MAVLink_message] = []
        for frame in self.frames:
            msgs = mav.parse_buffer(frame)
            assert msgs is not None and len(msgs) == 1
            out.extend(msgs)
        return out

    def last(self) -> mavlink2.MAVLink_message:
        return self.messages()[-1]


@pytest.fixture
def wire() -> Wire:
    return Wire()


@pytest.fixture
def cmd(wire: Wire) -> Commander:
    return Commander(wire)


def euler(q: list[float]) -> tuple[float, float, float]:
    """ZYX Euler angles [rad] of a (w, x, y, z) quaternion, written out independently."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


# ---------------------------------------------------------------- API identity with cflib

CFLIB_METHODS = sorted(
    name
    for name, member in inspect.getmembers(CflibCommander, inspect.isfunction)
    if not name.startswith("_")
)


def test_cflib_has_the_methods_the_brief_names() -> None:
    named = {
        "send_setpoint",
        "send_notify_setpoint_stop",
        "send_stop_setpoint",
        "send_velocity_world_setpoint",
        "send_zdistance_setpoint",
        "send_hover_setpoint",
        "send_position_setpoint",
    }
    assert named <= set(CFLIB_METHODS)


@pytest.mark.parametrize("name", CFLIB_METHODS)
def test_signature_matches_cflib(name: str) -> None:
    ours = getattr(Commander, name, None)
    assert ours is not None, f"Commander lacks cflib's {name}"

    def shape(fn: object) -> list[tuple[str, object, object]]:
        params = inspect.signature(fn).parameters.values()  # type: ignore[arg-type]
        return [(p.name, p.kind, p.default) for p in params]

    assert shape(ours) == shape(getattr(CflibCommander, name))


# ---------------------------------------------------------------- units and frames


def test_velocity_world_units_and_frame(cmd: Commander, wire: Wire) -> None:
    cmd.send_velocity_world_setpoint(1.0, 2.0, 3.0, 90.0)
    msg = wire.last()
    assert msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert msg.type_mask == codec.MASK_VELOCITY_YAW_RATE
    assert (msg.vx, msg.vy, msg.vz) == pytest.approx((2.0, 1.0, -3.0))
    # 90 deg/s counter-clockwise (ENU) is pi/2 rad/s, clockwise-positive in NED: -pi/2.
    assert abs(msg.yaw_rate) == pytest.approx(HALF_PI)
    assert msg.yaw_rate == pytest.approx(-HALF_PI)


@pytest.mark.parametrize(
    ("yaw_deg", "yaw_ned"),
    [(0.0, HALF_PI), (90.0, 0.0), (180.0, -HALF_PI), (-45.0, 0.75 * math.pi)],
)
def test_position_setpoint_units_and_frame(
    cmd: Commander, wire: Wire, yaw_deg: float, yaw_ned: float
) -> None:
    cmd.send_position_setpoint(1.0, 2.0, 3.0, yaw_deg)
    msg = wire.last()
    assert msg.type_mask == codec.MASK_POSITION_YAW
    assert (msg.x, msg.y, msg.z) == pytest.approx((2.0, 1.0, -3.0))
    assert msg.yaw == pytest.approx(yaw_ned)
    assert cmd.known_yaw == pytest.approx(math.radians(yaw_deg))


@pytest.mark.parametrize(
    ("yaw_enu", "vx", "vy", "v_ned"),
    [
        (0.0, 1.0, 0.0, (0.0, 1.0)),  # facing east, forward = east
        (HALF_PI, 1.0, 0.0, (1.0, 0.0)),  # facing north, forward = north
        (0.0, 0.0, 1.0, (1.0, 0.0)),  # facing east, left = north
        (math.pi, 0.5, 0.0, (0.0, -0.5)),  # facing west
    ],
)
def test_hover_setpoint_rotates_body_velocity_by_known_yaw(
    cmd: Commander,
    wire: Wire,
    yaw_enu: float,
    vx: float,
    vy: float,
    v_ned: tuple[float, float],
) -> None:
    cmd.observe_yaw(yaw_enu)
    cmd.send_hover_setpoint(vx, vy, 90.0, 0.8)
    msg = wire.last()
    assert msg.type_mask == codec.MASK_HOVER
    assert (msg.vx, msg.vy) == pytest.approx(v_ned, abs=1e-6)
    assert msg.z == pytest.approx(-0.8)
    assert msg.yaw_rate == pytest.approx(-HALF_PI)


def test_hover_default_yaw_is_zero(cmd: Commander, wire: Wire) -> None:
    assert cmd.known_yaw == 0.0
    cmd.send_hover_setpoint(1.0, 0.0, 0.0, 1.0)
    assert (wire.last().vx, wire.last().vy) == pytest.approx((0.0, 1.0), abs=1e-6)


@pytest.mark.parametrize(
    ("roll", "pitch", "a_ned"),
    [
        (0.0, 10.0, (0.0, GRAVITY * math.tan(math.radians(10.0)))),  # nose down: east
        (10.0, 0.0, (-GRAVITY * math.tan(math.radians(10.0)), 0.0)),  # right: south
    ],
)
def test_zdistance_maps_tilt_to_acceleration(
    cmd: Commander, wire: Wire, roll: float, pitch: float, a_ned: tuple[float, float]
) -> None:
    cmd.send_zdistance_setpoint(roll, pitch, -30.0, 0.5)
    msg = wire.last()
    assert msg.type_mask == codec.MASK_ZDISTANCE
    assert (msg.afx, msg.afy) == pytest.approx(a_ned, abs=1e-6)
    assert msg.z == pytest.approx(-0.5)
    assert msg.yaw_rate == pytest.approx(math.radians(30.0))


def test_send_setpoint_attitude(cmd: Commander, wire: Wire) -> None:
    cmd.send_setpoint(10.0, 5.0, 45.0, 35000)
    msg = wire.last()
    assert msg.get_type() == "SET_ATTITUDE_TARGET"
    assert msg.type_mask == codec.ATT_MASK_ANGLES_YAW_RATE
    roll, pitch, yaw = euler(list(msg.q))
    assert roll == pytest.approx(math.radians(10.0), abs=1e-6)
    assert pitch == pytest.approx(math.radians(-5.0), abs=1e-6)  # nose down = FRD negative
    assert yaw == pytest.approx(HALF_PI, abs=1e-6)  # known yaw 0 (east) in NED
    assert msg.body_yaw_rate == pytest.approx(math.pi / 4)  # legacy RPYT: clockwise positive
    assert msg.thrust == pytest.approx((35000 - 10001) / (60000 - 10001))


@pytest.mark.parametrize(
    ("thrust", "fraction"), [(0, 0.0), (10001, 0.0), (60000, 1.0), (0xFFFF, 1.0)]
)
def test_thrust_line(cmd: Commander, wire: Wire, thrust: int, fraction: float) -> None:
    cmd.send_setpoint(0.0, 0.0, 0.0, thrust)
    assert wire.last().thrust == pytest.approx(fraction)


def test_manual_percentage_matches_send_setpoint_thrust(cmd: Commander, wire: Wire) -> None:
    cmd.send_setpoint_manual(0.0, 0.0, 0.0, 50.0, False)
    cmd.send_setpoint(0.0, 0.0, 0.0, 10001 + 0.5 * (60000 - 10001))
    a, b = wire.messages()
    assert a.thrust == pytest.approx(0.5) and b.thrust == pytest.approx(0.5)


def test_manual_rate_mode(cmd: Commander, wire: Wire) -> None:
    cmd.send_setpoint_manual(30.0, 60.0, 90.0, 20.0, True)
    msg = wire.last()
    assert msg.type_mask == codec.ATT_MASK_RATES
    rates = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
    assert rates == pytest.approx((math.pi / 6, -math.pi / 3, HALF_PI))
    assert msg.thrust == pytest.approx(0.2)


def test_client_xmode_rotates_roll_pitch_like_cflib(cmd: Commander, wire: Wire) -> None:
    cmd.set_client_xmode(True)
    cmd.send_setpoint(10.0, 0.0, 0.0, 20000)
    roll, pitch, _ = euler(list(wire.last().q))
    assert math.degrees(roll) == pytest.approx(7.07, abs=1e-4)
    assert math.degrees(pitch) == pytest.approx(-7.07, abs=1e-4)


def test_full_state_setpoint(cmd: Commander, wire: Wire) -> None:
    s = math.sin(math.pi / 4)
    cmd.send_full_state_setpoint((1, 2, 3), (0.1, 0.2, 0.3), (0, 0, 1), (0, 0, s, s), 5, 6, 90)
    msg = wire.last()
    assert msg.type_mask == codec.MASK_FULL_STATE
    assert (msg.x, msg.y, msg.z) == pytest.approx((2, 1, -3))
    assert (msg.vx, msg.vy, msg.vz) == pytest.approx((0.2, 0.1, -0.3))
    assert (msg.afx, msg.afy, msg.afz) == pytest.approx((0, 0, -1))
    assert msg.yaw == pytest.approx(0.0, abs=1e-6)  # yaw 90° ccw from east = north
    assert msg.yaw_rate == pytest.approx(-HALF_PI)


def test_stop_setpoint_is_zero_velocity_hold(cmd: Commander, wire: Wire) -> None:
    cmd.send_stop_setpoint()
    msg = wire.last()
    assert msg.type_mask == codec.MASK_VELOCITY_YAW_RATE
    assert (msg.vx, msg.vy, msg.vz, msg.yaw_rate) == (0.0, 0.0, 0.0, 0.0)


# ---------------------------------------------------------------- range checks


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda c: c.send_setpoint(0, 0, 0, -1), "Thrust"),
        (lambda c: c.send_setpoint(0, 0, 0, 0x10000), "Thrust"),
        (lambda c: c.send_setpoint_manual(0, 0, 0, 100.5, False), "Thrust percentage"),
        (lambda c: c.send_setpoint_manual(0, 0, 0, -1, True), "Thrust percentage"),
        (lambda c: c.send_notify_setpoint_stop(-1), "remain_valid"),
        (lambda c: c.send_notify_setpoint_stop(2**32), "remain_valid"),
        (lambda c: c.send_velocity_world_setpoint(math.nan, 0, 0, 0), "vx"),
        (lambda c: c.send_position_setpoint(0, 0, math.inf, 0), "z"),
        (lambda c: c.send_hover_setpoint(0, 0, math.nan, 1), "yawrate"),
        (lambda c: c.send_zdistance_setpoint(90, 0, 0, 1), "roll"),
        (
            lambda c: c.send_full_state_setpoint(
                (0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0, 1), 0, 0, 0
            ),
            "pos",
        ),
        (
            lambda c: c.send_full_state_setpoint(
                (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0, 0), 0, 0, 0
            ),
            "quaternion",
        ),
    ],
)
def test_range_checks_raise_value_error(cmd: Commander, wire: Wire, call, match: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match=match):
        call(cmd)
    assert wire.frames == []


def test_cflib_raises_the_same_thrust_error() -> None:
    with pytest.raises(ValueError, match="Thrust must be between 0 and 0xFFFF"):
        CflibCommander(crazyflie=None).send_setpoint(0, 0, 0, 0x10000)
    with pytest.raises(ValueError, match="Thrust must be between 0 and 0xFFFF"):
        Commander(Wire()).send_setpoint(0, 0, 0, 0x10000)


def test_unknown_mode_rejected() -> None:
    with pytest.raises(ValueError, match="mode"):
        Commander(Wire(), mode="attitude")  # type: ignore[arg-type]


# ---------------------------------------------------------------- streaming state


def test_last_setpoint_and_resend(cmd: Commander, wire: Wire) -> None:
    assert cmd.last_setpoint is None and not cmd.resend()
    cmd.send_velocity_world_setpoint(0.5, 0.0, 0.0, 0.0)
    assert cmd.resend()
    a, b = wire.messages()
    assert b.get_seq() == a.get_seq() + 1
    assert (a.vx, a.vy, a.type_mask) == (b.vx, b.vy, b.type_mask)
    assert cmd.setpoints_sent == 2


def test_notify_setpoint_stop_sends_nothing_and_is_cleared_by_next_setpoint(
    cmd: Commander, wire: Wire
) -> None:
    cmd.send_stop_setpoint()
    cmd.send_notify_setpoint_stop(250)
    assert cmd.stop_request == StreamStop(0.25)
    assert len(wire.frames) == 1
    cmd.send_velocity_world_setpoint(0, 0, 0, 0)
    assert cmd.stop_request is None


# ---------------------------------------------------------------- position mode (Section VII-B)


def test_position_mode_integrates_velocity_into_goals(wire: Wire) -> None:
    cmd = Commander(wire, mode="position")
    # No position known yet: falls back to a velocity setpoint.
    cmd.send_velocity_world_setpoint(1.0, 0.0, 0.0, 0.0)
    assert wire.last().type_mask == codec.MASK_VELOCITY_YAW_RATE
    assert not cmd.integrating and not cmd.advance(0.1)

    cmd.observe_position((2.0, 3.0, 1.0))
    cmd.send_velocity_world_setpoint(1.0, 0.0, 0.5, 90.0)
    first = wire.last()
    assert first.type_mask == codec.MASK_POSITION_YAW
    assert (first.x, first.y, first.z) == pytest.approx((3.0, 2.0, -1.0))  # anchored at pose
    assert cmd.integrating

    assert cmd.advance(0.5)
    msg = wire.last()
    assert (msg.x, msg.y, msg.z) == pytest.approx((3.0, 2.5, -1.25))
    assert msg.yaw == pytest.approx(HALF_PI - math.pi / 4)  # yaw 0 + 90 deg/s * 0.5 s

    # A new velocity only changes what is integrated next; no frame of its own.
    n = len(wire.frames)
    cmd.send_velocity_world_setpoint(0.0, -2.0, 0.0, 0.0)
    assert len(wire.frames) == n
    cmd.advance(0.25)
    msg = wire.last()
    assert (msg.x, msg.y, msg.z) == pytest.approx((2.5, 2.5, -1.25))
    assert cmd.goal_enu == pytest.approx((2.5, 2.5, 1.25))

    # Stop holds the goal and ends integration.
    cmd.send_stop_setpoint()
    msg = wire.last()
    assert msg.type_mask == codec.MASK_POSITION_YAW
    assert (msg.x, msg.y) == pytest.approx((2.5, 2.5))
    assert not cmd.integrating and not cmd.advance(1.0)


def test_position_mode_goal_follows_position_setpoint(wire: Wire) -> None:
    cmd = Commander(wire, mode="position")
    cmd.send_position_setpoint(1.0, 1.0, 1.0, 0.0)
    cmd.send_velocity_world_setpoint(0.0, 1.0, 0.0, 0.0)
    cmd.advance(1.0)
    msg = wire.last()
    assert (msg.x, msg.y, msg.z) == pytest.approx((2.0, 1.0, -1.0))
    assert msg.yaw == pytest.approx(HALF_PI)


def test_velocity_mode_never_integrates(cmd: Commander) -> None:
    cmd.observe_position((0.0, 0.0, 1.0))
    cmd.send_velocity_world_setpoint(1.0, 0.0, 0.0, 0.0)
    assert not cmd.integrating and not cmd.advance(0.1)


def test_position_mode_resume_after_stop_request_sends_the_goal(wire: Wire) -> None:
    cmd = Commander(wire, mode="position")
    cmd.observe_position((1.0, 0.0, 1.0))
    cmd.send_velocity_world_setpoint(1.0, 0.0, 0.0, 0.0)
    cmd.advance(1.0)
    cmd.send_notify_setpoint_stop()
    n = len(wire.frames)
    cmd.send_velocity_world_setpoint(0.0, 1.0, 0.0, 0.0)
    assert len(wire.frames) == n + 1 and cmd.stop_request is None and cmd.integrating
    msg = wire.last()
    assert (msg.x, msg.y) == pytest.approx((0.0, 2.0))  # the goal, not the observed pose


# ---------------------------------------------------------------- position + velocity feed-forward


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_position_velocity_mode_sends_the_integrated_goal_with_the_velocity(wire: Wire) -> None:
    clock = FakeClock()
    cmd = Commander(wire, mode="position_velocity", clock=clock)
    cmd.send_velocity_world_setpoint(1.0, 0.0, 0.0, 0.0)  # no position yet: velocity only
    assert wire.last().type_mask == codec.MASK_VELOCITY_YAW_RATE
    cmd.observe_position((2.0, 3.0, 1.0))
    cmd.send_velocity_world_setpoint(1.0, 0.0, 0.5, 0.0)
    msg = wire.last()
    assert msg.type_mask == 1472  # position and velocity used, acceleration and yaw ignored
    assert (msg.x, msg.y, msg.z) == pytest.approx((3.0, 2.0, -1.0))  # anchored at the pose
    assert (msg.vx, msg.vy, msg.vz) == pytest.approx((0.0, 1.0, -0.5))  # ENU -> NED
    clock.t = 0.5  # the next command: the goal moved by the previous velocity over 0.5 s
    cmd.send_velocity_world_setpoint(0.0, -2.0, 0.0, 0.0)
    msg = wire.last()
    assert (msg.x, msg.y, msg.z) == pytest.approx((3.0, 2.5, -1.25))
    assert (msg.vx, msg.vy) == pytest.approx((-2.0, 0.0))
    assert not cmd.integrating  # the link re-streams it as it is: resend moves it on
    clock.t = 0.75
    assert cmd.resend()
    msg = wire.last()
    assert (msg.x, msg.y) == pytest.approx((2.5, 2.5)) and msg.vx == pytest.approx(-2.0)


def test_position_velocity_stop_holds_the_goal_reached(wire: Wire) -> None:
    clock = FakeClock()
    cmd = Commander(wire, mode="position_velocity", clock=clock)
    cmd.observe_position((0.0, 0.0, 1.0))
    cmd.send_velocity_world_setpoint(1.0, 0.0, 0.0, 0.0)
    clock.t = 1.0
    cmd.send_stop_setpoint()
    msg = wire.last()
    assert (msg.x, msg.y, msg.vx, msg.vy) == pytest.approx((0.0, 1.0, 0.0, 0.0))
    clock.t = 3.0
    cmd.resend()
    assert (wire.last().x, wire.last().y) == pytest.approx((0.0, 1.0))  # held, not integrated


def test_position_velocity_goal_restarts_at_a_position_setpoint(wire: Wire) -> None:
    clock = FakeClock()
    cmd = Commander(wire, mode="position_velocity", clock=clock)
    cmd.observe_position((0.0, 0.0, 1.0))
    cmd.send_velocity_world_setpoint(1.0, 0.0, 0.0, 0.0)
    clock.t = 10.0
    cmd.send_position_setpoint(5.0, 5.0, 1.0, 0.0)
    clock.t = 11.0
    cmd.send_velocity_world_setpoint(0.0, 1.0, 0.0, 0.0)  # from the new goal, no 10 s jump
    assert (wire.last().x, wire.last().y) == pytest.approx((5.0, 5.0))


def test_position_velocity_needs_a_clock(wire: Wire) -> None:
    cmd = Commander(wire, mode="position_velocity")
    cmd.observe_position((0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="needs a clock"):
        cmd.send_velocity_world_setpoint(1.0, 0.0, 0.0, 0.0)
