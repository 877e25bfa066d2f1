"""How a radio bridge keeps its vehicles in OFFBOARD: each link's start-up, retried while it
fails, and the re-engagement (a second :class:`OffboardStartup`) of a READY link whose vehicle
left OFFBOARD or disarmed while its agent still commands it."""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

from radio.served_vehicle import Vehicle
from radio.startup import LinkState, OffboardStartup
from radio.watchdog import Stream, needs_engage, px4_mode_name

ENGAGE_IDS: Final = (176, 400)  # MAV_CMD_DO_SET_MODE, MAV_CMD_COMPONENT_ARM_DISARM

Event = Callable[[Vehicle, float, str, bool], None]


def supervise_startup(v: Vehicle, now: float, retry_s: float, event: Event) -> None:
    """Note a failed start-up once and retry it every ``retry_s`` [s] while the stream is
    not stopped; note the first READY."""
    state = v.link.state
    if state is LinkState.FAILED:
        if not v.failed_noted:
            v.failed_noted = True
            v.startup_failures += 1
            v.failure = v.link.failure_reason
            v.retry_at = now + retry_s
            event(v, now, f"offboard start-up failed: {v.failure}; retrying", True)
        if now >= v.retry_at and v.watchdog.state is not Stream.STOPPED:
            v.failed_noted = False
            v.link.start_offboard(now)
    elif state is LinkState.READY and not v.ready_once:
        v.ready_once = True
        v.engage_hb = v.link.heartbeat
        event(v, now, "offboard start-up done: armed in OFFBOARD", False)


def _begin_engage(v: Vehicle, now: float, setpoints: int, event: Event) -> OffboardStartup | None:
    """A new re-engagement when one is needed, else None."""
    link = v.link
    if now < v.engage_retry_at or not needs_engage(
        link.state is LinkState.READY,
        v.watchdog.state,
        link.heartbeat,
        link.heartbeat is not v.engage_hb,
        False,
    ):
        return None
    mode = px4_mode_name(link.heartbeat)
    event(v, now, f"re-engaging OFFBOARD (vehicle {mode}, armed={link.armed})", False)
    e = v.engage = OffboardStartup(setpoints)
    e.start()
    v.engage_base = link.commander.setpoints_sent
    v.engage_seen = {cid: link.outcomes.get(cid) for cid in ENGAGE_IDS}
    return e


def _advance_engage(v: Vehicle, e: OffboardStartup, now: float) -> None:
    """Feed the re-engagement the setpoints streamed and the new outcomes of its commands."""
    link = v.link
    command = e.on_setpoints(link.commander.setpoints_sent - v.engage_base)
    if command is not None:
        link.send_command(command, now)
    for cid in ENGAGE_IDS:
        outcome = link.outcomes.get(cid)
        if outcome is not None and outcome is not v.engage_seen.get(cid):
            v.engage_seen[cid] = outcome
            command = e.on_outcome(outcome)
            if command is not None:
                link.send_command(command, now)


def supervise_engage(v: Vehicle, now: float, setpoints: int, retry_s: float, event: Event) -> None:
    """Re-engage OFFBOARD (``setpoints`` streamed, then mode, then arm) when needed; a failed
    re-engagement is tried again after ``retry_s`` [s]; a stream no longer fresh ends it."""
    e = v.engage or _begin_engage(v, now, setpoints, event)
    if e is None:
        return
    if v.watchdog.state is not Stream.FRESH:
        v.engage = None
        return
    _advance_engage(v, e, now)
    if e.state is LinkState.READY:
        v.engage, v.engage_hb = None, v.link.heartbeat
        v.engages += 1
        event(v, now, "re-engaged: OFFBOARD and armed", False)
    elif e.state is LinkState.FAILED:
        v.engage = None
        v.engage_failures += 1
        v.engage_retry_at = now + retry_s
        event(v, now, f"re-engagement failed: {e.reason}", True)
