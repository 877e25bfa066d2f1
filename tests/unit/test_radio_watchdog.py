"""radio.watchdog: the bridge's command-staleness table, re-engagement rule and bookkeeping.

Pure: times are arguments, no sleeps.  Every row of the watchdog table is exercised, and the
transitions are checked to happen within one tick of their thresholds at the bridge's rates.
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from radio.mavlink_codec import Heartbeat
from radio.watchdog import (
    Action,
    CommandWatchdog,
    LatencyWindow,
    Stream,
    WatchdogParams,
    needs_engage,
    px4_mode_name,
)

SEND, HOLD, STOP, NONE = Action.SEND, Action.HOLD, Action.STOP, Action.NONE
WAITING, FRESH, HOLDING, STOPPED = Stream.WAITING, Stream.FRESH, Stream.HOLDING, Stream.STOPPED
EPS = 1e-9


def run(events: list[tuple[str, float, int]]) -> list[tuple[Action, Stream]]:
    """Feed ``("cmd", t, seq)`` / ``("tick", t, _)`` events; (action, state) after each."""
    wd = CommandWatchdog()
    out = []
    for kind, t, seq in events:
        action = wd.on_command(seq, t) if kind == "cmd" else wd.tick(t)
        out.append((action, wd.state))
    return out


@pytest.mark.parametrize(
    ("events", "expected"),
    [
        pytest.param(  # WAITING: ticks do nothing, however late
            [("tick", 0.0, 0), ("tick", 100.0, 0)],
            [(NONE, WAITING), (NONE, WAITING)],
            id="waiting-tick",
        ),
        pytest.param([("cmd", 1.0, 1)], [(SEND, FRESH)], id="waiting-command"),
        pytest.param(
            [("cmd", 1.0, 1), ("cmd", 1.05, 2)],
            [(SEND, FRESH), (SEND, FRESH)],
            id="fresh-command",
        ),
        pytest.param(
            [("cmd", 1.0, 1), ("tick", 1.3 - EPS, 0), ("tick", 1.3, 0)],
            [(SEND, FRESH), (NONE, FRESH), (HOLD, HOLDING)],
            id="fresh-stale-at-0.3s",
        ),
        pytest.param(
            [
                ("cmd", 1.0, 1),
                ("tick", 1.3, 0),
                ("tick", 2.0, 0),
                ("tick", 3.0 - EPS, 0),
                ("tick", 3.0, 0),
            ],
            [(SEND, FRESH), (HOLD, HOLDING), (NONE, HOLDING), (NONE, HOLDING), (STOP, STOPPED)],
            id="holding-stop-at-2s",
        ),
        pytest.param(  # a late tick goes straight to STOPPED, no hold first
            [("cmd", 1.0, 1), ("tick", 3.5, 0)],
            [(SEND, FRESH), (STOP, STOPPED)],
            id="fresh-late-tick-stops",
        ),
        pytest.param(
            [("cmd", 1.0, 1), ("tick", 1.4, 0), ("cmd", 1.5, 2), ("tick", 1.7, 0)],
            [(SEND, FRESH), (HOLD, HOLDING), (SEND, FRESH), (NONE, FRESH)],
            id="holding-command-resumes",
        ),
        pytest.param(
            [("cmd", 1.0, 1), ("tick", 3.0, 0), ("tick", 50.0, 0), ("cmd", 60.0, 2)],
            [(SEND, FRESH), (STOP, STOPPED), (NONE, STOPPED), (SEND, FRESH)],
            id="stopped-stays-then-command-resumes",
        ),
        pytest.param(  # a duplicate and an older command are dropped and refresh nothing
            [("cmd", 1.0, 5), ("cmd", 1.2, 5), ("cmd", 1.25, 4), ("tick", 1.3, 0)],
            [(SEND, FRESH), (NONE, FRESH), (NONE, FRESH), (HOLD, HOLDING)],
            id="duplicate-and-old-dropped",
        ),
        pytest.param(  # dropped in HOLDING too: an old command must not resume the stream
            [("cmd", 1.0, 5), ("tick", 1.3, 0), ("cmd", 1.4, 3)],
            [(SEND, FRESH), (HOLD, HOLDING), (NONE, HOLDING)],
            id="old-command-does-not-resume",
        ),
        pytest.param(  # STOPPED resets the filter: a restarted agent counts from 1 again
            [("cmd", 1.0, 500), ("tick", 3.0, 0), ("cmd", 4.0, 1), ("cmd", 4.05, 1)],
            [(SEND, FRESH), (STOP, STOPPED), (SEND, FRESH), (NONE, FRESH)],
            id="stopped-resets-sequence-filter",
        ),
    ],
)
def test_watchdog_table(
    events: list[tuple[str, float, int]], expected: list[tuple[Action, Stream]]
) -> None:
    assert run(events) == expected


def test_counts_and_next_deadline() -> None:
    wd = CommandWatchdog(WatchdogParams(stale_after_s=0.3, stop_after_s=2.0))
    assert wd.next_deadline() is None and wd.last_command_at is None
    wd.on_command(1, 10.0)
    assert wd.next_deadline() == pytest.approx(10.3)
    wd.on_command(1, 10.1)  # duplicate: the deadline stays
    assert wd.next_deadline() == pytest.approx(10.3) and wd.last_seq == 1
    wd.tick(10.3)
    assert wd.next_deadline() == pytest.approx(12.0)
    wd.on_command(2, 10.5)  # resume
    wd.tick(12.5)  # late: straight to STOPPED
    assert wd.next_deadline() is None
    wd.on_command(3, 13.0)  # resume from STOPPED
    c = wd.counts
    assert (c.accepted, c.dropped_old, c.holds, c.stops, c.resumes) == (3, 1, 1, 1, 2)
    assert wd.last_command_at == 13.0


@pytest.mark.parametrize("rate_hz", [20.0, 50.0, 100.0, 250.0])
def test_transitions_within_one_tick_of_thresholds(rate_hz: float) -> None:
    """Ticking at ``rate_hz`` from a command at t0, HOLD comes in the first tick at or after
    t0 + 0.3 s and STOP in the first at or after t0 + 2.0 s."""
    dt = 1.0 / rate_hz
    t0 = 7.123
    wd = CommandWatchdog()
    wd.on_command(1, t0)
    seen: dict[Action, float] = {}
    for k in range(1, int(3.0 * rate_hz)):
        t = t0 + k * dt
        action = wd.tick(t)
        if action is not NONE:
            seen[action] = t
    assert set(seen) == {HOLD, STOP}
    assert t0 + 0.3 <= seen[HOLD] < t0 + 0.3 + dt + EPS
    assert t0 + 2.0 <= seen[STOP] < t0 + 2.0 + dt + EPS


def test_deadline_drives_the_transition() -> None:
    """Waking exactly at next_deadline() is enough: no extra tick is needed."""
    wd = CommandWatchdog(WatchdogParams(0.25, 1.5))
    wd.on_command(1, 0.1)
    deadline = wd.next_deadline()
    assert deadline is not None and wd.tick(deadline) is HOLD
    deadline = wd.next_deadline()
    assert deadline is not None and wd.tick(deadline) is STOP


@pytest.mark.parametrize(
    ("stale", "stop"), [(0.0, 2.0), (-0.1, 2.0), (0.5, 0.4), (0.3, math.inf), (math.nan, 2.0)]
)
def test_params_are_checked(stale: float, stop: float) -> None:
    with pytest.raises(ValueError, match="stale_after_s"):
        WatchdogParams(stale, stop)


def test_equal_thresholds_stop_directly() -> None:
    wd = CommandWatchdog(WatchdogParams(1.0, 1.0))
    wd.on_command(1, 0.0)
    assert wd.tick(1.0) is STOP and wd.state is STOPPED


# ---------------------------------------------------------------- re-engagement

ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
CUSTOM = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def hb(armed: bool, main: int, sub: int = 0, custom: bool = True) -> Heartbeat:
    base = (ARMED if armed else 0) | (CUSTOM if custom else 0)
    return Heartbeat(1, 1, 2, mavlink2.MAV_AUTOPILOT_PX4, base, main << 16 | sub << 24, 4)


OFFB_ARMED = hb(True, 6)
LOITER = hb(True, 4, 3)
LANDED = hb(False, 4, 6)


@pytest.mark.parametrize(
    ("ready", "stream", "heartbeat", "new", "engaging", "expected"),
    [
        (True, FRESH, LOITER, True, False, True),  # left OFFBOARD (failsafe hold)
        (True, FRESH, LANDED, True, False, True),  # landed and disarmed
        (True, FRESH, hb(False, 6), True, False, True),  # OFFBOARD but disarmed
        (True, FRESH, OFFB_ARMED, True, False, False),  # all well
        (True, FRESH, LOITER, False, False, False),  # heartbeat predates the last engage
        (True, FRESH, None, True, False, False),  # nothing heard yet
        (True, FRESH, LOITER, True, True, False),  # already engaging
        (False, FRESH, LOITER, True, False, False),  # first start-up not done
        (True, HOLDING, LOITER, True, False, False),  # no fresh command
        (True, STOPPED, LANDED, True, False, False),
        (True, WAITING, LOITER, True, False, False),
    ],
)
def test_needs_engage(
    ready: bool,
    stream: Stream,
    heartbeat: Heartbeat | None,
    new: bool,
    engaging: bool,
    expected: bool,
) -> None:
    assert needs_engage(ready, stream, heartbeat, new, engaging) is expected


# ---------------------------------------------------------------- bookkeeping


@pytest.mark.parametrize(
    ("heartbeat", "name"),
    [
        (None, "NONE"),
        (OFFB_ARMED, "OFFBOARD"),
        (LOITER, "AUTO_LOITER"),
        (LANDED, "AUTO_LAND"),
        (hb(False, 3), "POSCTL"),
        (hb(False, 1), "MANUAL"),
        (hb(False, 4, 42), "AUTO_42"),
        (hb(False, 77), "MODE_77"),
        (hb(True, 6, custom=False), "UNKNOWN"),
    ],
)
def test_px4_mode_name(heartbeat: Heartbeat | None, name: str) -> None:
    assert px4_mode_name(heartbeat) == name


def test_latency_window_percentiles_and_ring() -> None:
    w = LatencyWindow(size=4)
    assert w.summary() == {
        "count": 0,
        "mean_s": None,
        "p50_s": None,
        "p99_s": None,
        "run_p50_s": None,
        "run_p99_s": None,
        "max_s": None,
    }
    for x in (0.4, 0.1, 0.3, 0.2):
        w.add(x)
    assert (w.percentile(50), w.percentile(99), w.percentile(0), w.percentile(100)) == (
        0.2,
        0.4,
        0.1,
        0.4,
    )
    w.add(0.05)  # overwrites the oldest (0.4); max and mean keep the whole run
    assert w.percentile(100) == 0.3 and w.max == 0.4 and w.count == 5
    assert w.mean == pytest.approx(1.05 / 5)
    with pytest.raises(ValueError):
        w.percentile(101)
    with pytest.raises(ValueError):
        LatencyWindow(0)


def test_latency_window_run_percentiles_cover_samples_the_ring_forgot() -> None:
    w = LatencyWindow(size=10)
    for _ in range(980):
        w.add(0.002)
    for _ in range(20):  # 2 % slow samples, all before the ring's window
        w.add(0.5)
    for _ in range(10):
        w.add(0.001)
    assert w.percentile(99) == 0.001  # the ring only holds the last ten
    # 1,010 samples: rank 1,000 of the sorted run is a slow one, rank 505 a 2 ms one; each
    # reported at its 0.1 ms bin's upper edge
    assert w.run_percentile(99) == pytest.approx(0.5, abs=LatencyWindow.RUN_BIN_S)
    assert w.run_percentile(50) == pytest.approx(0.002, abs=LatencyWindow.RUN_BIN_S)
    assert w.run_percentile(100) == w.max == 0.5
    assert w.run_percentile(0) == pytest.approx(0.001, abs=LatencyWindow.RUN_BIN_S)
    with pytest.raises(ValueError):
        w.run_percentile(-1)
