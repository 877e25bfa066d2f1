"""A vehicle link's socket with the MAVLink link model both ways, measuring the latency of each
command's first setpoint where it leaves for the vehicle."""

from __future__ import annotations

import math
import socket
from collections import deque
from collections.abc import Callable
from typing import Final

from pymavlink.dialects.v20 import common as mavlink2

from deploy.base.linkmodel import DelayLine

_SETPOINT_IDS: Final = frozenset(
    {
        mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
        mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
    }
)


def bind_udp(host: str, port: int) -> socket.socket:
    """A non-blocking UDP socket bound to ``(host, port)`` (port 0: any free one)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setblocking(False)
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    return sock


def _is_setpoint(frame: bytes) -> bool:
    """A frame of this process's own :class:`radio.mavlink_codec.Encoder` that carries a
    setpoint (the message id of the MAVLink 2 header, bytes 7..9)."""
    return (
        len(frame) > 9
        and frame[0] == mavlink2.PROTOCOL_MARKER_V2
        and (frame[7] | frame[8] << 8 | frame[9] << 16) in _SETPOINT_IDS
    )


class Transport:
    """The socket of one :class:`VehicleLink`, with the MAVLink link model in both directions
    (``None`` lines pass straight through).  With ``learn_peer`` (``udpin``) the peer is whoever
    talked last; ``tag``, set before a command's setpoint, is its pose stamp [s]."""

    def __init__(
        self,
        sock: socket.socket,
        peer: tuple[str, int] | None,
        clock: Callable[[], float],
        on_latency: Callable[[float], None],
        *,
        out_line: DelayLine[tuple[bytes, list[float | None]]] | None = None,
        in_line: DelayLine[bytes] | None = None,
        learn_peer: bool = False,
    ) -> None:
        self._sock = sock
        self.peer = peer
        self._clock = clock
        self._on_latency = on_latency
        self.out_line = out_line
        self.in_line = in_line
        self._learn = learn_peer
        self._ready: deque[bytes] = deque()
        self.tag: float | None = None
        self.no_peer = 0
        self.send_errors = 0

    def fileno(self) -> int:
        return self._sock.fileno()

    def close(self) -> None:
        self._sock.close()

    def sendto(self, frame: bytes, _addr: object) -> int:
        tag = None
        if self.tag is not None and _is_setpoint(frame):
            tag, self.tag = self.tag, None
        if self.out_line is None:
            self._emit(frame, [tag], raise_errors=True)
        else:
            self.out_line.push(self._clock(), (frame, [tag]))
        return len(frame)

    def recv(self, bufsize: int) -> bytes:
        if self.in_line is None:
            return self._recv(bufsize)
        for _ in range(256):  # the waiting datagrams into the delay line
            try:
                self.in_line.push(self._clock(), self._recv(bufsize))
            except BlockingIOError:
                break
        if not self._ready:
            self._ready.extend(self.in_line.pop_due(self._clock()))
        if self._ready:
            return self._ready.popleft()
        raise BlockingIOError

    def _recv(self, bufsize: int) -> bytes:
        data, addr = self._sock.recvfrom(bufsize)
        if self._learn:
            self.peer = (addr[0], addr[1])
        return data

    def input_due(self, now: float) -> bool:
        """Delayed datagrams are waiting for the parser at ``now``."""
        if self._ready:
            return True
        due = self.in_line.next_due() if self.in_line is not None else None
        return due is not None and due <= now

    def flush(self, now: float) -> None:
        """Send every delayed frame due at ``now``."""
        if self.out_line is not None:
            for frame, tag in self.out_line.pop_due(now):
                self._emit(frame, tag, raise_errors=False)

    def next_due(self) -> float:
        """The next DelayLine delivery [s], or inf."""
        dues = (line.next_due() for line in (self.out_line, self.in_line) if line is not None)
        return min((t for t in dues if t is not None), default=math.inf)

    def _emit(self, frame: bytes, tag: list[float | None], *, raise_errors: bool) -> None:
        """Send ``frame``; ``tag`` is shared by a frame's duplicates, so only the first copy
        to leave is a latency sample."""
        if self.peer is None:
            self.no_peer += 1
            return
        try:
            self._sock.sendto(frame, self.peer)
        except OSError:
            if raise_errors:
                raise  # VehicleLink counts it
            self.send_errors += 1
            return
        stamp = tag[0]
        if stamp is not None:
            tag[0] = None
            self._on_latency(self._clock() - stamp)
