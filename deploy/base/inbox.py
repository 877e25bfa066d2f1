"""The one inbox type of every process shell: what Zenoh's callbacks and signal handlers hand
to the process's single loop.

Callbacks only enqueue ``(kind, item, arrived)`` items (``arrived``: ``time.perf_counter()``
[s]); the loop waits with :meth:`Inbox.wait` or its own ``select`` on :meth:`Inbox.fileno` and
takes them with :meth:`Inbox.drain`.  Past ``max_backlog`` items new ones are dropped and
counted; a dropped Zenoh query is finalised at once so its asker does not wait for a timeout.
"""

from __future__ import annotations

import contextlib
import functools
import queue
import select
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

Item = tuple[str, Any, float]


class Inbox:
    """A thread-safe FIFO with a wake-up socket; ``stop`` is set by :meth:`request_stop`."""

    def __init__(self, max_backlog: int = 4096) -> None:
        self.items: queue.SimpleQueue[Item] = queue.SimpleQueue()
        self.max_backlog = max_backlog
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._lock = threading.Lock()
        self.dropped = 0
        self.stop = False

    def put(self, kind: str, item: Any = None, wake: bool = True) -> bool:
        """Enqueue ``item`` as ``kind``; False (and counted) when the backlog is full.
        ``wake=False``: the loop finds it at its next turn, undisturbed."""
        if self.items.qsize() >= self.max_backlog:
            with self._lock:
                self.dropped += 1
            _finalise(item)
            return False
        self.items.put((kind, item, time.perf_counter()))
        if wake:
            self.wake()
        return True

    def sink(self, kind: str, wake: bool = True) -> Callable[[Any], bool]:
        """A callback that enqueues what it is given as ``kind``."""
        return functools.partial(self.put, kind, wake=wake)

    def wake(self) -> None:
        with contextlib.suppress(OSError):  # a full socket buffer already means "wake up"
            self._wake_w.send(b"\0")

    def request_stop(self) -> None:
        """Ask the loop to stop (safe from a signal handler)."""
        self.stop = True
        self.wake()

    def fileno(self) -> int:
        """The wake-up socket, readable when something was enqueued (for ``select``)."""
        return self._wake_r.fileno()

    def wait(self, timeout: float) -> None:
        """Block until something is enqueued, a stop is requested or ``timeout`` [s] passes."""
        if self.items.empty() and not self.stop:
            select.select([self._wake_r], [], [], max(0.0, timeout))
        self.clear_wake()

    def clear_wake(self) -> None:
        with contextlib.suppress(OSError):
            while self._wake_r.recv(4096):
                pass

    def drain(self, limit: int = 256) -> list[Item]:
        """Up to ``limit`` items, oldest first, without blocking."""
        out: list[Item] = []
        with contextlib.suppress(queue.Empty):
            while len(out) < limit:
                out.append(self.items.get_nowait())
        return out

    def close(self) -> None:
        self._wake_r.close()
        self._wake_w.close()


def _finalise(item: Any) -> None:
    """Drop a Zenoh query that will not be answered now (its asker sees the end)."""
    drop = getattr(item, "drop", None)
    if callable(drop) and hasattr(item, "reply"):
        with contextlib.suppress(Exception):
            drop()
