"""The radio bridge's per-vehicle decisions (pure: no clock, socket, thread or logging).

Times ``now`` [s] are arguments on the bridge's clock (mission time).  Three pieces:

* :class:`CommandWatchdog`: the command-staleness policy.  The bridge re-streams the last
  agent command (keep-alive) only while it is fresh; then it holds; then it stops streaming so
  that the vehicle's own watchdog (``world/offboard.py``: hold after 0.5 s, land after 2 s
  without setpoints) takes over.  A stale velocity is never re-streamed for longer than
  ``stale_after_s`` (that would be a fly-away).
* :func:`needs_engage`: when a fresh command should re-run the OFFBOARD start-up (mode, then
  arm) because the vehicle left OFFBOARD or disarmed.
* :class:`LatencyWindow` and :func:`px4_mode_name`: bookkeeping for the bridge's reports.

Command watchdog (``age`` = ``now`` - arrival of the last accepted command; the arrival is the
bridge's time after the agent->radio link, not the agent's stamp)::

    state     event                        next      action
    --------  ---------------------------  --------  -----------------------------------------
    WAITING   command                      FRESH     SEND   send_velocity_world_setpoint
    FRESH     command                      FRESH     SEND
    HOLDING   command                      FRESH     SEND   (resume)
    STOPPED   command                      FRESH     SEND   (resume; the bridge re-engages)
    FRESH     tick, age >= stale_after_s   HOLDING   HOLD   send_stop_setpoint (zero velocity)
    FRESH     tick, age >= stop_after_s    STOPPED   STOP   (a late tick skips HOLDING)
    HOLDING   tick, age >= stop_after_s    STOPPED   STOP   send_notify_setpoint_stop
    any       tick, otherwise              (same)    NONE

WAITING is the state from start-up to the first command: the bridge streams the zero-velocity
hold that the OFFBOARD start-up needs, so vehicles hover armed until their agent speaks.

Duplicates and reordering: a command whose ``seq`` is <= the last accepted ``seq`` is dropped
and counted (``dropped_old``); it does not refresh the watchdog.  In STOPPED the filter is
reset (the stream has ended; a restarted agent counts from 0 again), so a silent agent is never
locked out for longer than ``stop_after_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Final

from radio.mavlink_codec import (
    PX4_MAIN_MODE_ACRO,
    PX4_MAIN_MODE_ALTCTL,
    PX4_MAIN_MODE_AUTO,
    PX4_MAIN_MODE_MANUAL,
    PX4_MAIN_MODE_OFFBOARD,
    PX4_MAIN_MODE_POSCTL,
    PX4_MAIN_MODE_STABILIZED,
    Heartbeat,
)

# ================================================================ command watchdog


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


_TRANSITIONS: dict[tuple[Stream, str], tuple[Stream, Action]] = {
    (Stream.WAITING, "command"): (Stream.FRESH, Action.SEND),
    (Stream.FRESH, "command"): (Stream.FRESH, Action.SEND),
    (Stream.HOLDING, "command"): (Stream.FRESH, Action.SEND),
    (Stream.STOPPED, "command"): (Stream.FRESH, Action.SEND),
    (Stream.FRESH, "stale"): (Stream.HOLDING, Action.HOLD),
    (Stream.FRESH, "expired"): (Stream.STOPPED, Action.STOP),
    (Stream.HOLDING, "expired"): (Stream.STOPPED, Action.STOP),
}
"""(state, event) -> (next state, action): the table of the module docstring."""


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


@dataclass(frozen=True, slots=True)
class WatchdogCounts:
    """Counters of one :class:`CommandWatchdog`."""

    accepted: int
    dropped_old: int
    holds: int
    stops: int
    resumes: int


class CommandWatchdog:
    """The staleness policy of one vehicle (module docstring table)."""

    __slots__ = (
        "_accepted", "_dropped", "_holds", "_last_at", "_last_seq", "_resumes", "_since",
        "_stops", "params", "state",
    )

    def __init__(self, params: WatchdogParams | None = None) -> None:
        self.params = params or WatchdogParams()
        self.state = Stream.WAITING
        self._since = 0.0
        self._last_seq: int | None = None
        self._last_at: float | None = None
        self._accepted = self._dropped = self._holds = self._stops = self._resumes = 0

    @property
    def last_command_at(self) -> float | None:
        """Arrival time [s] of the last accepted command, None before the first."""
        return self._last_at

    @property
    def since(self) -> float:
        """When [s] the stream entered its current state: for HOLDING the instant the command
        went stale (``last_command_at + stale_after_s``, not the later tick that noticed)."""
        return self._since

    @property
    def last_seq(self) -> int | None:
        return self._last_seq

    @property
    def counts(self) -> WatchdogCounts:
        return WatchdogCounts(
            self._accepted, self._dropped, self._holds, self._stops, self._resumes
        )

    def is_old(self, seq: int) -> bool:
        """Would :meth:`on_command` drop a command numbered ``seq`` (a duplicate, or older than
        the last accepted one, while the stream has not stopped)?"""
        return (
            self.state is not Stream.STOPPED
            and self._last_seq is not None
            and seq <= self._last_seq
        )

    def on_command(self, seq: int, now: float) -> Action:
        """A command with sequence number ``seq`` arrived at ``now``: SEND, or NONE if it is a
        duplicate or older than the last accepted one (dropped and counted)."""
        if self.is_old(seq):
            self._dropped += 1
            return Action.NONE
        if self.state in (Stream.HOLDING, Stream.STOPPED):
            self._resumes += 1
        self._last_seq, self._last_at = seq, now
        self._accepted += 1
        return self._fire("command", now)

    def tick(self, now: float) -> Action:
        """Time passes: HOLD / STOP when the last command has grown stale, else NONE."""
        if self._last_at is None or self.state in (Stream.WAITING, Stream.STOPPED):
            return Action.NONE
        # Compared as absolute times, exactly as next_deadline() computes them, so that a
        # wake-up at the deadline always fires (now - last >= d can fail by round-off).
        if now >= self._last_at + self.params.stop_after_s:
            return self._fire("expired", self._last_at + self.params.stop_after_s)
        if self.state is Stream.FRESH and now >= self._last_at + self.params.stale_after_s:
            return self._fire("stale", self._last_at + self.params.stale_after_s)
        return Action.NONE

    def next_deadline(self) -> float | None:
        """When :meth:`tick` next has work [s], or None."""
        if self._last_at is None:
            return None
        if self.state is Stream.FRESH:
            return self._last_at + self.params.stale_after_s
        if self.state is Stream.HOLDING:
            return self._last_at + self.params.stop_after_s
        return None

    def _fire(self, event: str, at: float) -> Action:
        key = (self.state, event)
        if key not in _TRANSITIONS:
            raise RuntimeError(f"command watchdog: no transition for {event!r} in {self.state}")
        before = self.state
        self.state, action = _TRANSITIONS[key]
        if self.state is not before:
            self._since = at
        if action is Action.HOLD:
            self._holds += 1
        elif action is Action.STOP:
            self._stops += 1
        return action


# ================================================================ re-engagement


def needs_engage(
    startup_ready: bool,
    stream: Stream,
    heartbeat: Heartbeat | None,
    heartbeat_is_new: bool,
    engaging: bool,
) -> bool:
    """Re-run the OFFBOARD start-up (DO_SET_MODE, then ARM)?

    Only after the link's first start-up reached READY (``startup_ready``), while a fresh
    command streams, no re-engagement is running (``engaging``), and a heartbeat received
    since the last re-engagement ended (``heartbeat_is_new``; heartbeats come at 1 Hz, so an
    older one may predate it) says the vehicle is disarmed or not in OFFBOARD.
    """
    if not startup_ready or engaging or stream is not Stream.FRESH:
        return False
    if heartbeat is None or not heartbeat_is_new:
        return False
    return not (heartbeat.armed and heartbeat.offboard)


# ================================================================ bookkeeping


class LatencyWindow:
    """Latencies [s]: count, mean and max since start; p50 / p99 over the last ``size``, and
    over the whole run.

    A ring of the most recent ``size`` samples is the bounded reservoir (deterministic, and
    its percentiles describe the current regime rather than the whole run).  The whole run's
    percentiles come from a histogram of :data:`RUN_BIN_S` bins (a sample counts as the upper
    edge of its bin, so they are at most one bin above the exact ones).
    """

    RUN_BIN_S: Final = 1e-4

    __slots__ = ("_bins", "_i", "_ring", "_size", "count", "max", "total")

    def __init__(self, size: int = 4096) -> None:
        if size < 1:
            raise ValueError(f"size must be >= 1, got {size}")
        self._size = size
        self._ring: list[float] = []
        self._i = 0
        self.count = 0
        self.total = 0.0
        self.max: float | None = None
        self._bins: dict[int, int] = {}

    def add(self, latency: float) -> None:
        b = max(0, math.ceil(latency / self.RUN_BIN_S))
        self._bins[b] = self._bins.get(b, 0) + 1
        self.count += 1
        self.total += latency
        self.max = latency if self.max is None or latency > self.max else self.max
        if len(self._ring) < self._size:
            self._ring.append(latency)
        else:
            self._ring[self._i] = latency
            self._i = (self._i + 1) % self._size

    def percentile(self, q: float) -> float | None:
        """Nearest-rank percentile ``q`` in [0, 100] of the window, None if empty."""
        if not 0.0 <= q <= 100.0:
            raise ValueError(f"q must be in [0, 100], got {q!r}")
        if not self._ring:
            return None
        ranked = sorted(self._ring)
        k = max(1, math.ceil(q / 100.0 * len(ranked)))
        return ranked[k - 1]

    def run_percentile(self, q: float) -> float | None:
        """Nearest-rank percentile ``q`` in [0, 100] of every sample so far (to the bin's
        upper edge, never above the maximum), None if empty."""
        if not 0.0 <= q <= 100.0:
            raise ValueError(f"q must be in [0, 100], got {q!r}")
        if not self.count or self.max is None:
            return None
        rank = max(1, math.ceil(q / 100.0 * self.count))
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


_MAIN_MODE_NAMES = {
    PX4_MAIN_MODE_MANUAL: "MANUAL",
    PX4_MAIN_MODE_ALTCTL: "ALTCTL",
    PX4_MAIN_MODE_POSCTL: "POSCTL",
    PX4_MAIN_MODE_ACRO: "ACRO",
    PX4_MAIN_MODE_OFFBOARD: "OFFBOARD",
    PX4_MAIN_MODE_STABILIZED: "STABILIZED",
    8: "RATTITUDE",
}
_AUTO_SUB_MODE_NAMES = {
    1: "AUTO_READY",
    2: "AUTO_TAKEOFF",
    3: "AUTO_LOITER",
    4: "AUTO_MISSION",
    5: "AUTO_RTL",
    6: "AUTO_LAND",
    7: "AUTO_RTGS",
    8: "AUTO_FOLLOW_TARGET",
    9: "AUTO_PRECLAND",
}


def px4_mode_name(heartbeat: Heartbeat | None) -> str:
    """PX4 flight-mode name of a HEARTBEAT (``"OFFBOARD"``, ``"AUTO_LOITER"``, ...);
    ``"NONE"`` before the first heartbeat, ``"UNKNOWN"`` without a custom mode."""
    if heartbeat is None:
        return "NONE"
    main = heartbeat.main_mode
    if main == PX4_MAIN_MODE_AUTO:
        return _AUTO_SUB_MODE_NAMES.get(heartbeat.sub_mode, f"AUTO_{heartbeat.sub_mode}")
    if main == 0:
        return "UNKNOWN"
    return _MAIN_MODE_NAMES.get(main, f"MODE_{main}")
