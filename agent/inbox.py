"""The agent's inbox with the fast path (``fastpath.enabled``, :mod:`deploy.fastpath`).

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
import selectors
import socket
from typing import Any

from deploy import fastpath, wire

Item = tuple[str, Any, Any]


class FastInbox:
    """``put`` / ``get_nowait`` like the queue it replaces, and :meth:`wait` for the loop."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.items: queue.SimpleQueue[Item] = queue.SimpleQueue()
        self._read_fd, self._write_fd = os.pipe()
        os.set_blocking(self._read_fd, False)
        os.set_blocking(self._write_fd, False)
        self._selector = selectors.DefaultSelector()
        self._selector.register(self._read_fd, selectors.EVENT_READ, None)
        self._selector.register(sock, selectors.EVENT_READ, sock)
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
        ready = {key.data for key, _ in self._selector.select(0.0 if not self.items.empty()
                                                               else timeout)}
        batch: list[Item] = []
        if self.sock in ready:
            for payload in fastpath.recv_all(self.sock, limit):
                try:
                    msg = wire.decode(payload)
                except wire.WireError:
                    msg = None
                if type(msg) is wire.Pose:
                    batch.append(("pose", None, msg))
                    self.poses += 1
                elif type(msg) is wire.CloudReply:
                    body = None if type(msg.body) is wire.ErrorReply else msg.body
                    batch.append(("reply", msg.req, body))
                    self.replies += 1
                else:
                    batch.append(("bad", None, None))
                    self.bad += 1
        if None in ready:  # the pipe: a callback's item (or a signal's) is queued
            with contextlib.suppress(OSError):
                while os.read(self._read_fd, 4096):
                    pass
        if not self.items.empty():
            with contextlib.suppress(queue.Empty):
                while len(batch) < limit:
                    batch.append(self.items.get_nowait())
        return batch

    def close(self) -> None:
        self._selector.close()
        os.close(self._read_fd)
        os.close(self._write_fd)
