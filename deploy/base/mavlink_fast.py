"""One MAVLink 2 frame of a hot message, decoded and packed without pymavlink's slow paths.

The radio and the world exchange, per vehicle, a SET_POSITION_TARGET_LOCAL_NED for every
command and a LOCAL_POSITION_NED at the telemetry rate: 2,500 of each per second with 50
vehicles. pymavlink's ``parse_buffer`` walks every byte of a frame through its Python state
machine (11-16 µs a frame on this machine). A datagram that is exactly one clean frame needs
none of that: :func:`decode_frame` checks the header and the CRC (pymavlink's own ``x25crc``,
C-backed by ``fastcrc``) and unpacks the payload with the message's own ``struct``, building
the message object as pymavlink's ``MAVLink.decode`` builds it.

Anything else (another message type, a signed frame, two frames or junk in one datagram, a
bad length or CRC) returns ``None``, and the caller hands the datagram to pymavlink's robust
parser as before, which frames, counts and reports it: the fast path never decides that bytes
are bad, it only recognises the good ones it knows.

:func:`pack_frame` is the other way: the bytes ``cls(*values).pack(mav)`` would give (the
same sequence number, ids, trimmed payload and CRC), without building the message object and
its header objects first (4-7 µs a frame in pymavlink, 1-2 µs here). A test compares them
byte for byte.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Final

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.generator.mavcrc import x25crc

HEADER_LEN: Final = 10
CRC_LEN: Final = 2
_MAGIC_V2: Final = mavlink2.PROTOCOL_MARKER_V2

HOT_TYPES: Final = (
    mavlink2.MAVLink_set_position_target_local_ned_message,
    mavlink2.MAVLink_local_position_ned_message,
    mavlink2.MAVLink_heartbeat_message,
    mavlink2.MAVLink_command_ack_message,
)
"""The messages decoded here: every one of fixed-size scalar fields (no arrays, no strings),
so a payload's fields are the ``struct``'s values reordered by ``orders``."""

for _cls in HOT_TYPES:  # a pymavlink that changed these messages must fail loudly, here
    if sum(_cls.lengths) != len(_cls.lengths) or any(t.startswith("char") for t in _cls.fieldtypes):
        raise ImportError(f"{_cls.msgname} has array or string fields: not a hot type")

_BY_ID: Final = {cls.id: cls for cls in HOT_TYPES}
_HEADER_V2: Final = struct.Struct("<BBBBBBBHB")


def decode_frame(data: bytes) -> mavlink2.MAVLink_message | None:
    """The message if ``data`` is exactly one unsigned MAVLink 2 frame of a :data:`HOT_TYPES`
    type with a good CRC; ``None`` for anything else (parse it with pymavlink then)."""
    if not isinstance(data, bytes):
        data = bytes(data)  # the CRC's C code takes bytes
    n = len(data)
    if n < HEADER_LEN + CRC_LEN or data[0] != _MAGIC_V2 or data[2] != 0:
        return None  # not MAVLink 2, or incompatible flags (signing) set
    mlen = data[1]
    if n != HEADER_LEN + mlen + CRC_LEN:
        return None  # a truncated frame, or more than one frame in the datagram
    msg_id = data[7] | data[8] << 8 | data[9] << 16
    cls = _BY_ID.get(msg_id)
    if cls is None:
        return None
    crc = data[n - 2] | data[n - 1] << 8
    check = x25crc(data[1 : n - CRC_LEN])
    check.accumulate(bytes((cls.crc_extra,)))
    if check.crc != crc:
        return None
    size = cls.unpacker.size
    payload = data[HEADER_LEN : n - CRC_LEN]
    body = payload + bytes(size - mlen) if mlen < size else payload[:size]  # MAVLink 2 trims zeros
    values = cls.unpacker.unpack(body)
    msg = cls(*[values[k] for k in cls.orders])
    msg._signed = False
    msg._msgbuf = bytearray(data)
    msg._payload = bytearray(data[6 : n - CRC_LEN])  # what pymavlink's decode keeps there
    msg._crc = crc
    msg._header = mavlink2.MAVLink_header(msg_id, 0, data[3], mlen, data[4], data[5], data[6])
    return msg


def pack_frame(
    mav: mavlink2.MAVLink, cls: type[mavlink2.MAVLink_message], values: Sequence[float | int]
) -> bytes | None:
    """The frame ``cls(*values).pack(mav)`` gives, for a :data:`HOT_TYPES` ``cls`` and
    ``values`` in the message's field order; ``None`` when ``mav`` signs what it sends (let
    pymavlink pack and sign it). Like ``pack``, it leaves ``mav.seq`` alone: the sender
    counts it."""
    if mav.signing.sign_outgoing or cls.id not in _BY_ID:
        return None
    wire_values: list[float | int] = [0] * len(values)
    for value, k in zip(values, cls.orders, strict=True):
        wire_values[k] = value
    payload = cls.unpacker.pack(*wire_values)
    mlen = len(payload)
    while mlen > 1 and payload[mlen - 1] == 0:  # MAVLink 2 trims trailing zeros
        mlen -= 1
    frame = bytearray(
        _HEADER_V2.pack(_MAGIC_V2, mlen, 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                        cls.id & 0xFFFF, cls.id >> 16)
    )
    frame += payload[:mlen]
    check = x25crc(bytes(frame[1:]))
    check.accumulate(bytes((cls.crc_extra,)))
    frame += check.crc.to_bytes(2, "little")
    return bytes(frame)
