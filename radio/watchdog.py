"""The radio bridge's per-vehicle decisions (pure); times ``now`` [s] are mission time.

:class:`CommandWatchdog` re-streams the last command only while it is fresh, then holds (zero
velocity, ``stale_after_s``), then stops streaming (``stop_after_s``) so the vehicle's own
failsafe (``world/offboard.py``) takes over: a stale velocity is never re-streamed (a
fly-away).  ``age`` is measured from the command's arrival at the bridge.  A command whose
``seq`` is <= the last accepted one is dropped and counted; STOPPED resets that filter, so a
restarted agent is never locked out.  :func:`needs_engage` re-runs the OFFBOARD start-up;
:class:`LatencyWindow` and :func:`px4_mode_name` serve the reports."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import Enum
from typing import Final

from radio.mavlink_codec import Heartbeat
from radio.px4 import mode_name


class Stream(Enum):
    """What the bridge streams to one vehicle."""

    WAITING = "waiting"  # no command since start: hold setpoints
    FRESH = "fresh"  # re-stream the last command
    HOLDING = "holding"  # command stale: zero-velocity hold setpoints
    STOPPED = "stopped"  # not streaming: the vehicle's failsafe acts


class Action(Enum):
    """What the shell does with the vehicle's Commander."""

    NONE = "none"
    SEND = "send"  # send_velocity_world_setpoint(vx, vy, vz, 0.0) of the command
    HOLD = "hold"  # send_stop_setpoint()
    STOP = "stop"  # send_notify_setpoint_stop()


@dataclass(frozen=True, slots=True)
class WatchdogParams:
    """``stale_after_s`` [s]: age at which the bridge holds; ``stop_after_s`` [s]: age at which
    it stops streaming.  Need ``0 < stale_after_s <= stop_after_s``."""

    stale_after_s: float = 0.3
    stop_after_s: float = 2.0

    def __post_init__(self) -> None:
        ok = math.isfinite(self.stop_after_s) and 0.0 < self.stale_after_s <= self.stop_after_s
        if not ok:
            raise ValueError(
                "WatchdogParams: need 0 < stale_after_s <= stop_after_s (finite), got "
                f"{self.stale_after_s!r}, {self.stop_after_s!r}"
            )


@dataclass(slots=True)
class WatchdogCounts:
    """Counters of one :class:`CommandWatchdog`."""

    accepted: int = 0
    dropped_old: int = 0
    holds: int = 0
    stops: int = 0
    resumes: int = 0


class CommandWatchdog:
    """The staleness policy of one vehicle (module docstring)."""

    __slots__ = ("counts", "last_command_at", "last_seq", "params", "since", "state")

    def __init__(self, params: WatchdogParams | None = None) -> None:
        self.params = params or WatchdogParams()
        self.state = Stream.WAITING
        self.since = 0.0
        """When [s] the stream entered its current state (for HOLDING the instant the command
        went stale, not the later tick that noticed)."""
        self.last_seq: int | None = None
        self.last_command_at: float | None = None
        """Arrival time [s] of the last accepted command, None before the first."""
        self.counts = WatchdogCounts()

    def is_old(self, seq: int) -> bool:
        """Would :meth:`on_command` drop a command numbered ``seq`` (a duplicate, or older than
        the last accepted one, while the stream has not stopped)?"""
        return (
            self.state is not Stream.STOPPED and self.last_seq is not None and seq <= self.last_seq
        )

    def on_command(self, seq: int, now: float) -> Action:
        """A command with sequence number ``seq`` arrived at ``now``: SEND, or NONE if it is a
        duplicate or older than the last accepted one (dropped and counted)."""
        if self.is_old(seq):
            self.counts.dropped_old += 1
            return Action.NONE
        if self.state in (Stream.HOLDING, Stream.STOPPED):
            self.counts.resumes += 1
        self.last_seq, self.last_command_at = seq, now
        self.counts.accepted += 1
        self._enter(Stream.FRESH, now)
        return Action.SEND

    def tick(self, now: float) -> Action:
        """Time passes: HOLD / STOP when the last command has grown stale, else NONE."""
        if self.last_command_at is None or self.state in (Stream.WAITING, Stream.STOPPED):
            return Action.NONE
        # Compared as absolute times, exactly as next_deadline() computes them, so that a
        # wake-up at the deadline always fires (now - last >= d can fail by round-off).
        stop_at = self.last_command_at + self.params.stop_after_s
        stale_at = self.last_command_at + self.params.stale_after_s
        if now >= stop_at:
            self._enter(Stream.STOPPED, stop_at)
            self.counts.stops += 1
            return Action.STOP
        if self.state is Stream.FRESH and now >= stale_at:
            self._enter(Stream.HOLDING, stale_at)
            self.counts.holds += 1
            return Action.HOLD
        return Action.NONE

    def next_deadline(self) -> float | None:
        """When :meth:`tick` next has work [s], or None."""
        if self.last_command_at is None:
            return None
        if self.state is Stream.FRESH:
            return self.last_command_at + self.params.stale_after_s
        if self.state is Stream.HOLDING:
            return self.last_command_at + self.params.stop_after_s
        return None

    def _enter(self, state: Stream, at: float) -> None:
        if state is not self.state:
            self.state, self.since = state, at


def needs_engage(
    startup_ready: bool,
    stream: Stream,
    heartbeat: Heartbeat | None,
    heartbeat_is_new: bool,
    engaging: bool,
) -> bool:
    """Re-run the OFFBOARD start-up (DO_SET_MODE, then ARM)?  Only on a READY link with a
    fresh stream, when a heartbeat newer than the last re-engagement says disarmed or not
    OFFBOARD."""
    if not startup_ready or engaging or stream is not Stream.FRESH:
        return False
    if heartbeat is None or not heartbeat_is_new:
        return False
    return not (heartbeat.armed and heartbeat.offboard)


class LatencyWindow:
    """Latencies [s]: count, mean and max since start; p50 / p99 over the last ``size``, and
    over the whole run."""

    RUN_BIN_S: Final = 1e-4

    __slots__ = ("_bins", "_ring", "count", "last", "max", "total")

    def __init__(self, size: int = 4096) -> None:
        if size < 1:
            raise ValueError(f"size must be >= 1, got {size}")
        self._ring: deque[float] = deque(maxlen=size)
        self.count = 0
        self.total = 0.0
        self.max: float | None = None
        self.last: float | None = None
        self._bins: dict[int, int] = {}

    def add(self, latency: float) -> None:
        b = max(0, math.ceil(latency / self.RUN_BIN_S))
        self._bins[b] = self._bins.get(b, 0) + 1
        self.count += 1
        self.total += latency
        self.last = latency
        self.max = latency if self.max is None or latency > self.max else self.max
        self._ring.append(latency)

    def percentile(self, q: float) -> float | None:
        """Nearest-rank percentile ``q`` in [0, 100] of the window, None if empty."""
        k = _rank(q, len(self._ring))
        return sorted(self._ring)[k - 1] if k else None

    def run_percentile(self, q: float) -> float | None:
        """Nearest-rank percentile ``q`` in [0, 100] of every sample so far (to the bin's
        upper edge, never above the maximum), None if empty."""
        rank = _rank(q, self.count)
        if not rank or self.max is None:
            return None
        seen = 0
        for b in sorted(self._bins):
            seen += self._bins[b]
            if seen >= rank:
                return min(b * self.RUN_BIN_S, self.max)
        return self.max

    @property
    def mean(self) -> float | None:
        return self.total / self.count if self.count else None

    def summary(self) -> dict[str, float | int | None]:
        """count, mean_s, p50_s, p99_s (the last ``size`` samples), run_p50_s, run_p99_s
        (every sample), max_s."""
        return {
            "count": self.count,
            "mean_s": self.mean,
            "p50_s": self.percentile(50.0),
            "p99_s": self.percentile(99.0),
            "run_p50_s": self.run_percentile(50.0),
            "run_p99_s": self.run_percentile(99.0),
            "max_s": self.max,
        }


def _rank(q: float, n: int) -> int:
    """Nearest rank (1-based) of percentile ``q`` in [0, 100] among ``n`` samples; 0 if none."""
    if not 0.0 <= q <= 100.0:
        raise ValueError(f"q must be in [0, 100], got {q!r}")
    return max(1, math.ceil(q / 100.0 * n)) if n else 0


def px4_mode_name(heartbeat: Heartbeat | None) -> str:
    """PX4 flight-mode name of a HEARTBEAT (``"OFFBOARD"``, ``"AUTO_LOITER"``, ...);
    ``"NONE"`` before the first heartbeat, ``"UNKNOWN"`` without a custom mode."""
    return "NONE" if heartbeat is None else mode_name(heartbeat.main_mode, heartbeat.sub_mode)
