"""The shared inbox: FIFO order, wake-ups, the backlog bound, stop requests."""

from __future__ import annotations

import threading
import time

from deploy.base.inbox import Inbox


def test_items_come_out_in_order_with_their_kind_and_arrival_time() -> None:
    box = Inbox()
    before = time.perf_counter()
    box.sink("pose")(1)
    box.put("reply", 2)
    items = box.drain()
    assert [(k, v) for k, v, _ in items] == [("pose", 1), ("reply", 2)]
    assert all(before <= t <= time.perf_counter() for _, _, t in items)
    assert box.drain() == []
    box.close()


def test_wait_returns_when_another_thread_enqueues() -> None:
    box = Inbox()
    threading.Timer(0.05, box.put, ("cmd", 7)).start()
    t0 = time.monotonic()
    box.wait(10.0)
    assert time.monotonic() - t0 < 5.0  # woken by the put, not by the 10 s timeout
    assert [(k, v) for k, v, _ in box.drain()] == [("cmd", 7)]
    box.close()


def test_wait_times_out_when_nothing_comes() -> None:
    box = Inbox()
    t0 = time.monotonic()
    box.wait(0.05)
    assert time.monotonic() - t0 >= 0.04
    box.close()


def test_a_full_backlog_drops_and_counts_and_finalises_queries() -> None:
    class Query:
        dropped = False

        def reply(self) -> None: ...

        def drop(self) -> None:
            self.dropped = True

    box = Inbox(max_backlog=2)
    assert box.put("a", 1) and box.put("a", 2)
    q = Query()
    assert not box.put("query", q)
    assert box.dropped == 1 and q.dropped
    assert len(box.drain(limit=10)) == 2
    box.close()


def test_a_stop_request_ends_a_wait_and_is_seen() -> None:
    box = Inbox()
    threading.Timer(0.05, box.request_stop).start()
    box.wait(10.0)
    assert box.stop
    box.close()
