"""The agent's inbox with the fast path (``fastpath.enabled``, :mod:`deploy.base.fastpath`).

Without the fast path the agent's loop waits on a ``queue.SimpleQueue`` that Zenoh's callbacks
fill.  With it, its poses come as datagrams on a UDP socket, and the loop must wake for
either: it waits in ``select(2)`` on the socket and on a wake-up pipe that every ``put``
writes a byte to (the radio bridge's pattern).  A pose then costs one wake-up of the loop and
one ``recv``, with no Zenoh thread and no router on its way.  With ``fastpath.cloud`` the
cloud's replies come on the same socket (``CloudReply`` datagrams), and the loop takes them
like any other input.
"""

from __future__ import annotations

import contextlib
import os
import queue
import select
import socket
from typing import Any

from deploy.base import fastpath, wire

Item = tuple[str, Any, Any]


def answer_of(reply: wire.CloudReply) -> Any:
    """What the shell gets of a cloud reply, on Zenoh or as a datagram: its body, or None for
    an ``ErrorReply`` (a refusal counts as no answer)."""
    return None if isinstance(reply.body, wire.ErrorReply) else reply.body


class FastInbox:
    """``put`` / ``get_nowait`` like the queue it replaces, and :meth:`wait` for the loop."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.items: queue.SimpleQueue[Item] = queue.SimpleQueue()
        self._read_fd, self._write_fd = os.pipe()
        os.set_blocking(self._read_fd, False)
        os.set_blocking(self._write_fd, False)
        # epoll itself, not ``selectors``: a pose is one wake-up of the loop, and the
        # selector's Python layer was a tenth of what the loop did per pose (docs/RUNTIME.md)
        self._epoll = select.epoll()
        self._epoll.register(self._read_fd, select.EPOLLIN)
        self._epoll.register(sock.fileno(), select.EPOLLIN)
        self._sock_fd = sock.fileno()
        self.poses = 0  # datagrams taken as poses
        self.replies = 0  # datagrams taken as the cloud's replies
        self.bad = 0  # datagrams that were neither

    def put(self, item: Item) -> None:
        """Enqueue and wake the loop (Zenoh threads, signal handlers); never blocks."""
        self.items.put(item)
        with contextlib.suppress(OSError):  # a full pipe already wakes the loop
            os.write(self._write_fd, b"\0")

    def get_nowait(self) -> Item:
        return self.items.get_nowait()

    def wait(self, timeout: float, limit: int) -> list[Item]:
        """What has arrived, waiting up to ``timeout`` [s] for a first input: the datagrams
        (decoded into ``("pose", None, Pose)``, ``("reply", req, body)`` for a ``CloudReply``
        -- ``body`` None for an ``ErrorReply``, as on Zenoh -- or ``("bad", None, None)``),
        then the queue's items, at most ``limit`` in all."""
        items = self.items
        events = self._epoll.poll(0.0 if not items.empty() else timeout)
        batch: list[Item] = []
        piped = False
        for fd, _ in events:
            if fd == self._sock_fd:
                self._take_datagrams(batch, limit)
            else:
                piped = True
        if piped:  # the pipe: a callback's item (or a signal's) is queued
            with contextlib.suppress(OSError):
                while os.read(self._read_fd, 4096):
                    pass
        if not items.empty():
            with contextlib.suppress(queue.Empty):
                while len(batch) < limit:
                    batch.append(items.get_nowait())
        return batch

    def _take_datagrams(self, batch: list[Item], limit: int) -> None:
        """Every datagram waiting on the socket (up to ``limit`` in ``batch``), decoded."""
        for payload in fastpath.recv_all(self.sock, limit - len(batch)):
            try:
                msg = wire.decode(payload)
            except wire.WireError:
                msg = None
            kind = type(msg)
            if kind is wire.Pose:
                batch.append(("pose", None, msg))
                self.poses += 1
            elif kind is wire.CloudReply:
                batch.append(("reply", msg.req, answer_of(msg)))
                self.replies += 1
            else:
                batch.append(("bad", None, None))
                self.bad += 1

    def close(self) -> None:
        self._epoll.close()
        os.close(self._read_fd)
        os.close(self._write_fd)
