"""The pure parts of a vehicle link (docs/VEHICLES.md, "Modes"): COMMAND_LONG retries and ACK
matching (:class:`CommandTracker`), PX4's OFFBOARD start-up (:class:`OffboardStartup`: stream N
setpoints, DO_SET_MODE(6), ARM) and a setpoint stream's keep-alive (:func:`keepalive_action`)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from pymavlink.dialects.v20 import common as mavlink2

from radio.mavlink_codec import CommandAck, CommandLong, arm_command, set_mode_command
from radio.watchdog import LatencyWindow


def _name(enum: str, value: int, unknown: str) -> str:
    entry = mavlink2.enums[enum].get(value)
    return entry.name.removeprefix(f"{enum}_") if entry else f"{unknown} {value}"


@dataclass(frozen=True, slots=True)
class CommandOutcome:
    """The final word on one command: ``result`` is a MAV_RESULT, or None if never ACKed."""

    command: int
    result: int | None
    attempts: int

    @property
    def accepted(self) -> bool:
        return self.result == mavlink2.MAV_RESULT_ACCEPTED

    def describe(self) -> str:
        tries = f"{self.attempts} attempt{'s' if self.attempts != 1 else ''}"
        command = _name("MAV_CMD", self.command, "command")
        result = "no ACK" if self.result is None else _name("MAV_RESULT", self.result, "result")
        return f"{command}: {result} after {tries}"


@dataclass(slots=True)
class _Pending:
    command: CommandLong
    sent_at: float
    attempts: int
    last_result: int | None = None


class CommandTracker:
    """Outstanding COMMAND_LONGs, at most one per command id (a new one replaces the old); each
    is resent after ``timeout_s`` without a final ACK, up to ``max_retries`` times; IN_PROGRESS
    restarts the wait, TEMPORARILY_REJECTED waits for the next resend."""

    def __init__(self, timeout_s: float = 0.3, max_retries: int = 5) -> None:
        if not timeout_s > 0.0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s!r}")
        if max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, got {max_retries!r}")
        self.timeout_s = timeout_s
        self.max_retries = max_retries
        self._pending: dict[int, _Pending] = {}
        self.sent = 0
        self.retries = 0
        self.unmatched_acks = 0
        self.latency = LatencyWindow()
        """ACK latency [s]: from the latest transmission of a command to its ACK."""

    def is_pending(self, command: int) -> bool:
        return command in self._pending

    def submit(self, command: CommandLong, now: float) -> CommandLong:
        """Track ``command`` (first transmission at ``now``); returns the frame to send."""
        self._pending[command.command] = _Pending(command, now, 1)
        self.sent += 1
        return command

    def on_ack(self, ack: CommandAck, now: float) -> CommandOutcome | None:
        """Match an ACK; returns the outcome if it is final for its command."""
        pending = self._pending.get(ack.command)
        if pending is None:
            self.unmatched_acks += 1
            return None
        self.latency.add(now - pending.sent_at)
        if ack.result == mavlink2.MAV_RESULT_IN_PROGRESS:
            pending.sent_at = now
            return None
        if ack.result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED:
            pending.last_result = ack.result
            return None
        del self._pending[ack.command]
        return CommandOutcome(ack.command, ack.result, pending.attempts)

    def expire(self, now: float) -> tuple[list[CommandLong], list[CommandOutcome]]:
        """Commands to retransmit now, and commands given up on (no final ACK)."""
        resend: list[CommandLong] = []
        gave_up: list[CommandOutcome] = []
        for cid, pending in list(self._pending.items()):
            if now - pending.sent_at < self.timeout_s:
                continue
            if pending.attempts > self.max_retries:
                del self._pending[cid]
                gave_up.append(CommandOutcome(cid, pending.last_result, pending.attempts))
                continue
            pending.command = pending.command.retry()
            pending.sent_at = now
            pending.attempts += 1
            self.sent += 1
            self.retries += 1
            resend.append(pending.command)
        return resend, gave_up

    def next_deadline(self) -> float | None:
        """When :meth:`expire` next has work [s], or None."""
        if not self._pending:
            return None
        return min(p.sent_at for p in self._pending.values()) + self.timeout_s


class LinkState(Enum):
    IDLE = "idle"
    STREAMING = "streaming"
    SETTING_MODE = "setting_mode"
    ARMING = "arming"
    READY = "ready"
    FAILED = "failed"


_AWAITS: dict[LinkState, tuple[CommandLong, LinkState]] = {
    LinkState.SETTING_MODE: (set_mode_command(), LinkState.ARMING),
    LinkState.ARMING: (arm_command(True), LinkState.READY),
}
"""A state awaiting a command's ACK: that command (sent on entering the state) and the state
its acceptance leads to (a refusal, or no ACK, leads to FAILED)."""


class OffboardStartup:
    """The OFFBOARD start-up sequence (module docstring); each step returns the command to send."""

    def __init__(self, setpoints_before_mode: int = 10) -> None:
        if setpoints_before_mode < 1:
            raise ValueError(f"setpoints_before_mode must be >= 1, got {setpoints_before_mode}")
        self.setpoints_before_mode = setpoints_before_mode
        self.state = LinkState.IDLE
        self.reason = ""

    def start(self) -> None:
        if self.state not in (LinkState.IDLE, LinkState.FAILED):
            raise RuntimeError(f"offboard start-up: no transition for 'start' in {self.state}")
        self.state, self.reason = LinkState.STREAMING, ""

    def on_setpoints(self, streamed: int) -> CommandLong | None:
        """``streamed`` setpoints have been sent since :meth:`start`."""
        if self.state is LinkState.STREAMING and streamed >= self.setpoints_before_mode:
            return self._enter(LinkState.SETTING_MODE)
        return None

    def on_outcome(self, outcome: CommandOutcome) -> CommandLong | None:
        """A final command outcome; ignored unless it is the one this state awaits."""
        awaited = _AWAITS.get(self.state)
        if awaited is None or outcome.command != awaited[0].command:
            return None
        if outcome.accepted:
            return self._enter(awaited[1])
        self.reason = outcome.describe()
        return self._enter(LinkState.FAILED)

    def _enter(self, state: LinkState) -> CommandLong | None:
        self.state = state
        awaited = _AWAITS.get(state)
        return awaited[0] if awaited is not None else None


class KeepAlive(Enum):
    """What a setpoint stream's keep-alive does at one look (:func:`keepalive_action`)."""

    WAIT = "wait"  # not due yet, nothing sent yet, or the stream has stopped
    ADVANCE = "advance"  # move the integrating goal on by ``now - last_sent`` and send it
    RESEND = "resend"  # send the last setpoint again


def keepalive_action(
    now: float, last_sent: float | None, period: float, *, stopped: bool, integrating: bool
) -> KeepAlive:
    """The keep-alive of a setpoint stream last sent at ``last_sent`` [s] (None: never): after
    ``period`` [s] an integrating goal (position mode) is advanced, any other setpoint re-sent;
    a stopped stream (watchdog or ``send_notify_setpoint_stop``) is left to the vehicle's
    failsafe."""
    if stopped or last_sent is None or now - last_sent < period:
        return KeepAlive.WAIT
    return KeepAlive.ADVANCE if integrating else KeepAlive.RESEND
