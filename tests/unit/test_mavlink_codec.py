"""radio.mavlink_codec: what we encode, pymavlink decodes to the expected fields, and the
reused message objects give the bytes pymavlink's own ``*_encode(...).pack`` gives; what the
vehicle sends decodes to ENU records; junk becomes counted bad data, and one parser kept over
many datagrams parses each as a fresh one would."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from radio import mavlink_codec as codec

HALF_PI = 0.5 * math.pi


class _Sink:
    def __init__(self) -> None:
        self.data = b""

    def write(self, b: bytes) -> None:
        self.data += bytes(b)


def parse_one(frame: bytes) -> mavlink2.MAVLink_message:
    """Decode one frame with a fresh, independent pymavlink parser (strict: raises on junk)."""
    mav = mavlink2.MAVLink(None)
    msgs = mav.parse_buffer(frame)
    assert msgs is not None and len(msgs) == 1
    return msgs[0]


def vehicle_frame(build: str, *args: object, sysid: int = 1, compid: int = 1) -> bytes:
    """A frame as a vehicle would send it, built with pymavlink's own ``*_encode``."""
    sink = _Sink()
    mav = mavlink2.MAVLink(sink, srcSystem=sysid, srcComponent=compid)
    mav.send(getattr(mav, f"{build}_encode")(*args))
    return sink.data


# ---------------------------------------------------------------- frames


@pytest.mark.parametrize(
    ("enu", "ned"),
    [
        ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),  # east
        ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0)),  # north
        ((0.0, 0.0, 1.0), (0.0, 0.0, -1.0)),  # up
        ((1.5, -2.0, 3.0), (-2.0, 1.5, -3.0)),
    ],
)
def test_enu_ned_swap(enu: tuple[float, ...], ned: tuple[float, ...]) -> None:
    assert codec.enu_to_ned(enu) == ned
    assert codec.ned_to_enu(ned) == enu


@pytest.mark.parametrize(
    ("yaw_enu", "yaw_ned"),
    [
        (0.0, HALF_PI),  # facing east
        (HALF_PI, 0.0),  # facing north
        (math.pi, -HALF_PI),  # facing west
        (-HALF_PI, -math.pi),  # facing south (wrapped into [-pi, pi))
        (math.pi / 4, math.pi / 4),  # north-east
    ],
)
def test_yaw_conversion(yaw_enu: float, yaw_ned: float) -> None:
    assert codec.yaw_enu_to_ned(yaw_enu) == pytest.approx(yaw_ned)
    assert codec.wrap_pi(codec.yaw_ned_to_enu(yaw_ned) - yaw_enu) == pytest.approx(0.0, abs=1e-12)


def test_yaw_conversion_round_trip_random() -> None:
    rng = np.random.default_rng(7)
    for yaw in rng.uniform(-10.0, 10.0, size=200):
        back = codec.yaw_ned_to_enu(codec.yaw_enu_to_ned(float(yaw)))
        assert -math.pi <= back < math.pi
        assert codec.wrap_pi(back - yaw) == pytest.approx(0.0, abs=1e-9)


def test_quaternion_round_trip() -> None:
    rng = np.random.default_rng(3)
    for roll, pitch, yaw in rng.uniform(-1.2, 1.2, size=(50, 3)):
        q = codec.quaternion_from_euler(roll, pitch, yaw)
        assert sum(c * c for c in q) == pytest.approx(1.0)
        assert codec.yaw_from_quaternion(*q) == pytest.approx(yaw)


# ---------------------------------------------------------------- outgoing


@pytest.mark.parametrize(
    ("target", "mask", "fields"),
    [
        (
            codec.velocity_target((1.0, 2.0, 3.0), yaw_rate_enu=0.5),
            1479,
            {"vx": 2.0, "vy": 1.0, "vz": -3.0, "yaw_rate": -0.5},
        ),
        (
            codec.velocity_target((0.0, -1.0, 0.0), yaw_enu=0.0),
            2503,
            {"vx": -1.0, "vy": 0.0, "vz": 0.0, "yaw": HALF_PI},
        ),
        (
            codec.position_target((1.0, 2.0, 3.0), yaw_enu=HALF_PI),
            2552,
            {"x": 2.0, "y": 1.0, "z": -3.0, "yaw": 0.0},
        ),
        (
            codec.position_target((4.0, 0.0, 1.0), yaw_rate_enu=-0.25),
            1528,
            {"x": 0.0, "y": 4.0, "z": -1.0, "yaw_rate": 0.25},
        ),
    ],
)
def test_position_target_round_trip(
    target: codec.PositionTarget, mask: int, fields: dict[str, float]
) -> None:
    enc = codec.Encoder(target_system=3, target_component=1, source_system=250)
    frame = enc.encode(target)
    assert frame[0] == mavlink2.PROTOCOL_MARKER_V2
    msg = parse_one(frame)
    assert msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert (msg.get_srcSystem(), msg.target_system, msg.target_component) == (250, 3, 1)
    assert msg.coordinate_frame == mavlink2.MAV_FRAME_LOCAL_NED
    assert msg.type_mask == mask
    for name, value in fields.items():
        assert getattr(msg, name) == pytest.approx(value, abs=1e-6), name


@pytest.mark.parametrize(
    ("mask", "used"),
    [
        (codec.MASK_VELOCITY_YAW_RATE, {"VX", "VY", "VZ", "YAW_RATE"}),
        (codec.MASK_VELOCITY_YAW, {"VX", "VY", "VZ", "YAW"}),
        (codec.MASK_POSITION_YAW, {"X", "Y", "Z", "YAW"}),
        (codec.MASK_POSITION_YAW_RATE, {"X", "Y", "Z", "YAW_RATE"}),
        (codec.MASK_HOVER, {"VX", "VY", "Z", "YAW_RATE"}),
        (codec.MASK_ZDISTANCE, {"AX", "AY", "Z", "YAW_RATE"}),
    ],
)
def test_type_masks_ignore_exactly_the_unused_fields(mask: int, used: set[str]) -> None:
    fields = ["X", "Y", "Z", "VX", "VY", "VZ", "AX", "AY", "AZ", "YAW", "YAW_RATE"]
    for f in fields:
        bit = getattr(mavlink2, f"POSITION_TARGET_TYPEMASK_{f}_IGNORE")
        assert bool(mask & bit) == (f not in used), f
    assert not mask & mavlink2.POSITION_TARGET_TYPEMASK_FORCE_SET


def test_attitude_target_round_trip() -> None:
    q = codec.quaternion_from_euler(0.1, -0.2, 0.3)
    frame = codec.Encoder().encode(
        codec.AttitudeTarget(
            codec.ATT_MASK_ANGLES_YAW_RATE, q=q, body_rates=(0, 0, 0.4), thrust=0.6
        )
    )
    msg = parse_one(frame)
    assert msg.get_type() == "SET_ATTITUDE_TARGET"
    assert msg.type_mask == codec.ATT_MASK_ANGLES_YAW_RATE
    assert list(msg.q) == pytest.approx(list(q), abs=1e-6)
    assert (msg.body_yaw_rate, msg.thrust) == pytest.approx((0.4, 0.6))


@pytest.mark.parametrize(
    ("command", "cmd_id", "params"),
    [
        (codec.arm_command(True), 400, (1, 0, 0, 0, 0, 0, 0)),
        (codec.arm_command(False), 400, (0, 0, 0, 0, 0, 0, 0)),
        (codec.arm_command(True, force=True), 400, (1, 21196, 0, 0, 0, 0, 0)),
        (codec.set_mode_command(), 176, (1, 6, 0, 0, 0, 0, 0)),
        (codec.set_mode_command(4, 3), 176, (1, 4, 3, 0, 0, 0, 0)),
        (codec.land_command(), 21, (0, 0, 0, math.nan, 0, 0, 0)),
    ],
)
def test_command_long_round_trip(
    command: codec.CommandLong, cmd_id: int, params: tuple[float, ...]
) -> None:
    msg = parse_one(codec.Encoder(target_system=2).encode(command))
    assert msg.get_type() == "COMMAND_LONG"
    assert (msg.command, msg.target_system, msg.target_component) == (cmd_id, 2, 1)
    assert msg.confirmation == 0
    got = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
    for g, want in zip(got, params, strict=True):
        assert (math.isnan(g) and math.isnan(want)) or g == pytest.approx(want)


def test_retry_increments_confirmation() -> None:
    cmd = codec.arm_command(True).retry().retry()
    assert parse_one(codec.Encoder().encode(cmd)).confirmation == 2


def test_encoder_sequence_numbers_advance() -> None:
    enc = codec.Encoder()
    seqs = [parse_one(enc.encode(codec.land_command())).get_seq() for _ in range(3)]
    assert seqs == [0, 1, 2]


_f32 = st.floats(width=32, allow_nan=False)


@given(
    st.lists(
        st.tuples(_f32, _f32, _f32, st.sampled_from([1479, 2503, 2552])), min_size=1, max_size=6
    )
)
def test_reused_setpoint_message_packs_what_pymavlink_packs(
    targets: list[tuple[float, float, float, int]],
) -> None:
    """Every setpoint refills one message object: byte for byte the frame of a fresh
    ``set_position_target_local_ned_encode(...)`` sent by a second, independent sender, for
    a run of setpoints (sequence numbers, trimmed zeros, CRC); a command in between too."""
    enc = codec.Encoder(target_system=4, source_system=250)
    ref = mavlink2.MAVLink(
        _Sink(), srcSystem=250, srcComponent=mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER
    )
    for vx, vy, vz, mask in targets:
        target = codec.PositionTarget(mask, velocity_ned=(vx, vy, vz), yaw_rate_ned=vz)
        sink = ref.file
        sink.data = b""
        ref.send(
            ref.set_position_target_local_ned_encode(
                0,
                4,
                mavlink2.MAV_COMP_ID_AUTOPILOT1,
                mavlink2.MAV_FRAME_LOCAL_NED,
                mask,
                0.0,
                0.0,
                0.0,
                vx,
                vy,
                vz,
                0.0,
                0.0,
                0.0,
                0.0,
                vz,
            )
        )
        assert enc.encode(target) == sink.data
        sink.data = b""
        ref.send(
            ref.command_long_encode(
                4, 1, mavlink2.MAV_CMD_NAV_LAND, 0, 0.0, 0.0, 0.0, math.nan, 0.0, 0.0, 0.0
            )
        )
        assert enc.encode(codec.land_command()) == sink.data


def test_vehicle_encoder_packs_what_pymavlink_packs() -> None:
    """The vehicle's frames, the reused LOCAL_POSITION_NED among them, are pymavlink's own."""
    enc = codec.VehicleEncoder(7)
    sink = _Sink()
    ref = mavlink2.MAVLink(sink, srcSystem=7, srcComponent=1)

    def sent(msg: mavlink2.MAVLink_message) -> bytes:
        sink.data = b""
        ref.send(msg)
        return sink.data

    for k in range(3):
        pos, vel = (1.0 + k, -2.5, -1.0), (0.125 * k, 0.0, 0.5)
        assert enc.local_position(10 * k, pos, vel) == sent(
            ref.local_position_ned_encode(10 * k, *pos, *vel)
        )
    hb = enc.heartbeat(CUSTOM | ARMED, 6 << 16, mavlink2.MAV_STATE_ACTIVE)
    assert hb == sent(
        ref.heartbeat_encode(
            mavlink2.MAV_TYPE_QUADROTOR,
            mavlink2.MAV_AUTOPILOT_PX4,
            CUSTOM | ARMED,
            6 << 16,
            mavlink2.MAV_STATE_ACTIVE,
            3,
        )
    )
    assert enc.command_ack(176, 0, 255, 191) == sent(ref.command_ack_encode(176, 0, 0, 0, 255, 191))
    (dec,) = codec.Decoder(system=7).feed(enc.local_position(1500, (1.0, 2.0, -3.0), (0, 0, 0)))
    assert isinstance(dec, codec.LocalPosition) and dec.position_enu == (2.0, 1.0, 3.0)


@pytest.mark.parametrize("kw", [{"target_system": 256}, {"source_component": -1}])
def test_encoder_rejects_bad_ids(kw: dict[str, int]) -> None:
    with pytest.raises(ValueError, match=next(iter(kw))):
        codec.Encoder(**kw)


# ---------------------------------------------------------------- incoming


def _heartbeat(base_mode: int, main: int, sub: int, autopilot: int = 12) -> bytes:
    custom = (main << 16) | (sub << 24)
    return vehicle_frame("heartbeat", 2, autopilot, base_mode, custom, 4)


CUSTOM = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED


@pytest.mark.parametrize(
    ("frame", "armed", "main", "sub", "offboard"),
    [
        (_heartbeat(CUSTOM | ARMED, 6, 0), True, 6, 0, True),
        (_heartbeat(CUSTOM, 6, 0), False, 6, 0, True),
        (_heartbeat(CUSTOM | ARMED, 4, 3), True, 4, 3, False),  # AUTO.LOITER
        (_heartbeat(ARMED, 6, 0), True, 0, 0, False),  # custom mode not enabled
    ],
)
def test_heartbeat_decode(frame: bytes, armed: bool, main: int, sub: int, offboard: bool) -> None:
    dec = codec.Decoder(system=1)
    (hb,) = dec.feed(frame)
    assert isinstance(hb, codec.Heartbeat)
    assert (hb.armed, hb.main_mode, hb.sub_mode, hb.offboard) == (armed, main, sub, offboard)
    assert hb.is_autopilot
    assert dec.bad_data == 0


def test_gcs_heartbeat_is_not_an_autopilot() -> None:
    (hb,) = codec.Decoder().feed(_heartbeat(0, 0, 0, autopilot=mavlink2.MAV_AUTOPILOT_INVALID))
    assert isinstance(hb, codec.Heartbeat) and not hb.is_autopilot


def test_command_ack_decode() -> None:
    frame = vehicle_frame("command_ack", 176, 0, 0, 0, 255, 191)
    (ack,) = codec.Decoder(system=1).feed(frame)
    assert ack == codec.CommandAck(1, 176, 0, 255, 191)
    assert ack.accepted


def test_local_position_decode_to_enu() -> None:
    frame = vehicle_frame("local_position_ned", 1500, 1.0, 2.0, -3.0, 0.1, 0.2, -0.3)
    (pos,) = codec.Decoder(system=1).feed(frame)
    assert isinstance(pos, codec.LocalPosition)
    assert pos.time_boot_s == pytest.approx(1.5)
    assert pos.position_enu == pytest.approx((2.0, 1.0, 3.0))
    assert pos.velocity_enu == pytest.approx((0.2, 0.1, 0.3))


def test_attitude_decode_to_enu_yaw() -> None:
    (att,) = codec.Decoder().feed(vehicle_frame("attitude", 0, 0.1, 0.2, 0.0, 0, 0, 0))
    assert isinstance(att, codec.Attitude)
    assert att.yaw_enu == pytest.approx(HALF_PI)  # NED yaw 0 = facing north
    assert (att.roll, att.pitch) == pytest.approx((0.1, 0.2))


def _bad_crc(frame: bytes) -> bytes:
    return frame[:-1] + bytes([frame[-1] ^ 0xFF])


GOOD = vehicle_frame("command_ack", 400, 0, 0, 0, 0, 0)


@pytest.mark.parametrize(
    ("datagram", "records", "bad"),
    [
        (b"\x00\x01garbage", 0, 1),
        (b"junk" + GOOD, 1, 1),
        (_bad_crc(GOOD), 0, 1),
        (GOOD[:7], 0, 1),  # truncated
        (GOOD + GOOD[:5], 1, 1),  # trailing partial frame
        (b"", 0, 0),
        (GOOD + GOOD, 2, 0),
    ],
)
def test_junk_is_counted_not_raised(datagram: bytes, records: int, bad: int) -> None:
    dec = codec.Decoder(system=1)
    assert len(dec.feed(datagram)) == records
    assert dec.bad_data == bad
    # The decoder recovers: the next clean datagram decodes.
    assert len(dec.feed(GOOD)) == 1
    assert dec.bad_data == bad


def test_non_finite_telemetry_is_bad_data() -> None:
    dec = codec.Decoder()
    frame = vehicle_frame("local_position_ned", 0, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert dec.feed(frame) == []
    assert dec.bad_data == 1


def test_foreign_and_ignored_messages_are_counted() -> None:
    dec = codec.Decoder(system=1)
    assert dec.feed(vehicle_frame("command_ack", 400, 0, 0, 0, 0, 0, sysid=2)) == []
    assert dec.feed(vehicle_frame("system_time", 1, 2)) == []
    assert (dec.foreign, dec.ignored, dec.bad_data, dec.messages) == (1, 1, 0, 0)


_PIECES = (
    GOOD,
    GOOD[:7],
    GOOD[:-3],
    _bad_crc(GOOD),
    b"junk",
    b"\xfd\x05",
    vehicle_frame("system_time", 1, 2),
    b"",
)


def _fresh(datagram: bytes) -> tuple[list[bytes], int, int]:
    msgs, bad, unknown = codec.DatagramParser().parse(datagram)
    return [bytes(m.get_msgbuf()) for m in msgs], bad, unknown


@given(st.lists(st.lists(st.sampled_from(_PIECES), max_size=4).map(b"".join), max_size=12))
def test_one_parser_parses_each_datagram_as_a_fresh_one(datagrams: list[bytes]) -> None:
    """The parser a link keeps carries nothing from one datagram to the next: a truncated
    frame at the end of one never swallows the next one's frames."""
    kept = codec.DatagramParser()
    for datagram in datagrams:
        msgs, bad, unknown = kept.parse(datagram)
        assert ([bytes(m.get_msgbuf()) for m in msgs], bad, unknown) == _fresh(datagram)


def test_unknown_message_ids_are_counted_apart() -> None:
    unknown = bytearray(GOOD)
    unknown[7:10] = (0xFF, 0xFF, 0x00)  # message id 65535: not in the common dialect
    msgs, bad, n_unknown = codec.DatagramParser().parse(bytes(unknown) + GOOD)
    assert (len(msgs), bad, n_unknown) == (1, 0, 1)  # framed by its length; no CRC extra known


def test_random_bytes_never_raise() -> None:
    rng = np.random.default_rng(11)
    dec = codec.Decoder(system=1)
    for _ in range(300):
        n = int(rng.integers(1, 120))
        data = rng.integers(0, 256, size=n, dtype=np.uint8).tobytes()
        if rng.random() < 0.3:
            data = bytes([mavlink2.PROTOCOL_MARKER_V2]) + data
        dec.feed(data)
    assert dec.bad_data > 0
    assert len(dec.feed(GOOD)) == 1
