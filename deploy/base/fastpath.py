"""The fast path (``fastpath.enabled``): poses and velocity commands as UDP datagrams.

On this machine a message through Zenoh (client, router hop, their threads) costs four to
five times what a datagram costs (docs/RUNTIME.md, the UDP floor), and a fleet of 50 carries
10,000 of them a second on its hot path alone: the world's poses to the agents and the
agents' commands to the radio.  Real labs stream mocap the same way (NatNet, Vicon's SDK).
So with the fast path:

* each agent binds a UDP socket on ``fastpath.host`` and advertises it on
  ``wire.fast_pose_key(p, i)`` (a :class:`~deploy.base.wire.FastAddress`); the world sends that
  agent's poses there, and publishes only ``fastpath.watch_hz`` of them a second on Zenoh
  (for the observers, ``circumnav status``, recordings; every pose while it has no address);
* each radio binds one and advertises it on ``wire.fast_cmd_key(p, radio)``; its agents send
  their commands there once they know it (on Zenoh until then).

Addresses are published at start and once a second (:class:`Advertiser`): a process that
comes later, or comes back, learns them within a second.  Each datagram is one message of
the wire schema, decoded as strictly as on Zenoh.  The link models (``links.mocap``,
``links.command``) act where they did, in the world and in the radio, whatever carries the
bytes.  This module holds the socket and address mechanics only; no Zenoh import.
"""

from __future__ import annotations

import contextlib
import socket
from collections.abc import Callable
from typing import Any

from deploy.base import wire

ADVERTISE_PERIOD_S = 1.0
"""How often a process publishes its address again [s]."""
RECV_BUFFER = 1 << 20
"""Receive buffer asked of the kernel [bytes]: a second of a 50-vehicle radio's commands."""
MAX_DATAGRAM = wire.MAX_PAYLOAD


def bind(host: str) -> socket.socket:
    """A non-blocking UDP socket on ``host`` at a port the kernel picks."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECV_BUFFER)
        sock.bind((host, 0))
        sock.setblocking(False)
    except BaseException:
        sock.close()
        raise
    return sock


def address_of(sock: socket.socket) -> wire.FastAddress:
    host, port = sock.getsockname()[:2]
    return wire.FastAddress(str(host), int(port))


def recv_all(sock: socket.socket, limit: int = 1024) -> list[bytes]:
    """Every datagram waiting on the non-blocking ``sock`` (at most ``limit``)."""
    out: list[bytes] = []
    recv = sock.recv
    with contextlib.suppress(BlockingIOError, InterruptedError):
        while len(out) < limit:
            out.append(recv(MAX_DATAGRAM))
    return out


class Advertiser:
    """Publishes ``address`` with ``put`` now and then every ``period`` [s] (call
    :meth:`due` from the process's loop)."""

    def __init__(self, put: Callable[[bytes], None], address: wire.FastAddress,
                 period: float = ADVERTISE_PERIOD_S) -> None:
        self._put, self.address, self.period = put, address, period
        self._payload = wire.encode(address)
        self._next = -float("inf")
        self.sent = 0

    def due(self, now: float) -> float:
        """Publish if due at monotonic time ``now``; returns when it is due next."""
        if now >= self._next:
            self._put(self._payload)
            self.sent += 1
            self._next = now + self.period
        return self._next


class AddressBook:
    """Destinations learnt from ``FastAddress`` samples, by the id their key names (agent
    index or radio name); ``on_sample`` is a Zenoh callback (one dict store, thread-safe
    enough under the GIL).  Junk is counted, never raised."""

    def __init__(self, id_of: Callable[[str], Any]) -> None:
        self._id_of = id_of
        self.to: dict[Any, tuple[str, int]] = {}
        self.bad = 0
        self.updates = 0

    def on_sample(self, sample: Any) -> None:
        try:
            msg = wire.decode(sample.payload.to_bytes(), wire.FastAddress)
            key = self._id_of(str(sample.key_expr))
        except (wire.WireError, ValueError):
            self.bad += 1
            return
        dest = (msg.host, msg.port)
        if self.to.get(key) != dest:
            self.to[key] = dest
            self.updates += 1
