"""Unit tests of deploy.base.mavlink_fast: the fast path decodes exactly what pymavlink decodes, and
leaves everything else to pymavlink's robust parser."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from deploy.base.mavlink_fast import HOT_TYPES, decode_frame, pack_frame

_f32 = st.floats(width=32, allow_nan=False)
_u8 = st.integers(0, 255)


def _reference(buf: bytes) -> list[mavlink2.MAVLink_message]:
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    return parser.parse_buffer(buf) or []


def _same(fast: mavlink2.MAVLink_message, ref: mavlink2.MAVLink_message) -> None:
    assert type(fast) is type(ref)
    for name in ref.fieldnames:
        a, b = getattr(fast, name), getattr(ref, name)
        assert a == b or (math.isnan(a) and math.isnan(b)), name
    assert fast.get_header().__dict__ == ref.get_header().__dict__
    assert (fast.get_srcSystem(), fast.get_srcComponent(), fast.get_seq()) == (
        ref.get_srcSystem(), ref.get_srcComponent(), ref.get_seq()
    )
    assert fast.get_msgbuf() == ref.get_msgbuf()
    assert fast.get_crc() == ref.get_crc()
    assert fast._payload == ref._payload


def _sender(sysid: int, compid: int, seq: int) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return mav


@given(
    sysid=_u8, compid=_u8, seq=_u8,
    mask=st.integers(0, 0xFFFF),
    frame=_u8,
    values=st.lists(_f32, min_size=11, max_size=11),
    boot=st.integers(0, 2**32 - 1),
)
def test_a_setpoint_decodes_as_pymavlink_decodes_it(sysid, compid, seq, mask, frame, values, boot):
    mav = _sender(sysid, compid, seq)
    buf = mav.set_position_target_local_ned_encode(boot, 1, 1, frame, mask, *values).pack(mav)
    fast = decode_frame(buf)
    assert fast is not None
    (ref,) = _reference(buf)
    _same(fast, ref)


@given(sysid=_u8, seq=_u8, values=st.lists(_f32, min_size=6, max_size=6),
       boot=st.integers(0, 2**32 - 1))
def test_telemetry_decodes_as_pymavlink_decodes_it(sysid, seq, values, boot):
    mav = _sender(sysid, 1, seq)
    buf = mav.local_position_ned_encode(boot, *values).pack(mav)
    fast = decode_frame(buf)
    assert fast is not None
    _same(fast, _reference(buf)[0])


def test_heartbeats_and_acks_decode_as_pymavlink_decodes_them():
    mav = _sender(7, 1, 42)
    for msg in (
        mav.heartbeat_encode(2, 12, 157, 6 << 16, 4, 3),
        mav.heartbeat_encode(0, 0, 0, 0, 0, 0),  # all zeros: the payload is trimmed to 1 byte
        mav.command_ack_encode(400, 0, 0, 0, 255, 190),
        mav.command_ack_encode(176, 1, 0, 0, 0, 0),
    ):
        buf = msg.pack(mav)
        fast = decode_frame(buf)
        assert fast is not None
        _same(fast, _reference(buf)[0])


def test_everything_else_is_left_to_pymavlink():
    mav = _sender(1, 1, 0)
    good = mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0, *([0.5] * 11)).pack(mav)
    bad_crc = good[:-1] + bytes(((good[-1] + 1) % 256,))
    signed = good[:2] + b"\x01" + good[3:]
    other = mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)
    mav1 = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    v1 = mav1.heartbeat_encode(2, 12, 0, 0, 4, 3).pack(mav1, force_mavlink1=True)
    for junk in (b"", b"\xfd", good[:-1], good + good, good + b"\x00", bad_crc, signed, other, v1,
                 b"\x00" * len(good)):
        assert decode_frame(junk) is None, junk
    assert decode_frame(bytearray(good)) is not None  # a buffer that is not bytes decodes too
    assert {cls.id for cls in HOT_TYPES} == {
        mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
        mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        mavlink2.MAVLINK_MSG_ID_HEARTBEAT,
        mavlink2.MAVLINK_MSG_ID_COMMAND_ACK,
    }


@given(sysid=_u8, compid=_u8, seq=_u8, mask=st.integers(0, 0xFFFF), frame=_u8,
       values=st.lists(_f32, min_size=11, max_size=11), boot=st.integers(0, 2**32 - 1),
       target=_u8)
def test_a_setpoint_packs_byte_for_byte_as_pymavlink_packs_it(
    sysid, compid, seq, mask, frame, values, boot, target
):
    mav = _sender(sysid, compid, seq)
    fields = (boot, target, 1, frame, mask, *values)
    ref = mavlink2.MAVLink_set_position_target_local_ned_message(*fields).pack(mav)
    assert pack_frame(mav, mavlink2.MAVLink_set_position_target_local_ned_message, fields) == ref
    assert mav.seq == seq  # the sender counts its sequence, as with pymavlink's pack


@given(sysid=_u8, seq=_u8, values=st.lists(_f32, min_size=6, max_size=6),
       boot=st.integers(0, 2**32 - 1))
def test_telemetry_packs_byte_for_byte_as_pymavlink_packs_it(sysid, seq, values, boot):
    mav = _sender(sysid, 1, seq)
    fields = (boot, *values)
    ref = mavlink2.MAVLink_local_position_ned_message(*fields).pack(mav)
    assert pack_frame(mav, mavlink2.MAVLink_local_position_ned_message, fields) == ref
    zeros = (0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # a payload of zeros keeps one byte
    assert pack_frame(mav, mavlink2.MAVLink_local_position_ned_message, zeros) == (
        mavlink2.MAVLink_local_position_ned_message(*zeros).pack(mav))


def test_a_signing_sender_or_a_cold_type_is_left_to_pymavlink():
    mav = _sender(1, 1, 0)
    assert pack_frame(mav, mavlink2.MAVLink_command_long_message, (1,) * 11) is None
    mav.signing.sign_outgoing = True
    assert pack_frame(mav, mavlink2.MAVLink_local_position_ned_message, (0,) * 7) is None
