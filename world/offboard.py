"""PX4-like arming / flight-mode / offboard-watchdog state machine (pure; every input carries
its time ``t`` [s]).  :func:`handle` maps ``(state, event) -> (state, ack)`` (a MAV_RESULT for
commands); :func:`guidance` and :func:`vehicle_setpoint` say what the dynamics track.

``fresh`` = a setpoint less than ``hold_timeout`` (0.5 s) old; ``phase(m)``: OFFBOARD ->
OFFBOARD, AUTO_LAND -> LANDING, POSCTL / AUTO_LOITER -> ARMED::

    phase      input              guard                      -> phase          ack
    ---------  -----------------  -------------------------  ----------------  --------------------
    DISARMED   Arm                mode OFFBOARD and not fresh   DISARMED       TEMPORARILY_REJECTED
    DISARMED   Arm                otherwise                     phase(mode)    ACCEPTED
    armed      Arm                                              (unchanged)    ACCEPTED
    any        Disarm                                           DISARMED       ACCEPTED
    any        SetMode OFFBOARD   not fresh                     (unchanged)    TEMPORARILY_REJECTED
    any        SetMode m          m supported (fresh if OFFB.)  phase(m) if armed, mode := m
                                                                               ACCEPTED
    any        SetMode m          m not supported               (unchanged)    DENIED
    any        Land               = SetMode AUTO_LAND
    OFFBOARD   Tick               age >= hold_timeout (0.5 s)   HOLD           (watchdog_holds += 1)
    HOLD       Tick               age >= land_timeout (2 s)     LANDING        (watchdog_lands += 1)
    HOLD       SetpointReceived                                 OFFBOARD       (resume)
    LANDING    LandDetected                                     DISARMED       mode := AUTO_LAND
    other      SetpointReceived                                 (unchanged)    (stored, counted)

HOLD keeps the mode OFFBOARD, so a fresh setpoint resumes; LANDING is sticky (only SetMode or
Disarm ends it).  Disarm is always accepted (falling is not modelled)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum, IntEnum

from radio.px4 import Px4AutoSubMode, Px4MainMode
from world import vehicle


class MavResult(IntEnum):
    """MAVLink ``MAV_RESULT`` values used in COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Phase(Enum):
    DISARMED = "disarmed"
    ARMED = "armed"  # armed, not offboard: holding position
    OFFBOARD = "offboard"  # tracking the offboard setpoint
    HOLD = "hold"  # offboard-loss failsafe: holding position
    LANDING = "landing"


class FlightMode(Enum):
    """PX4 flight modes the machine accepts; value = (main_mode, sub_mode)."""

    POSCTL = (int(Px4MainMode.POSCTL), 0)
    AUTO_LOITER = (int(Px4MainMode.AUTO), int(Px4AutoSubMode.LOITER))
    AUTO_LAND = (int(Px4MainMode.AUTO), int(Px4AutoSubMode.LAND))
    OFFBOARD = (int(Px4MainMode.OFFBOARD), 0)


_MODE_BY_CODE = {m.value: m for m in FlightMode}

_ARMED_PHASE = {
    FlightMode.POSCTL: Phase.ARMED,
    FlightMode.AUTO_LOITER: Phase.ARMED,
    FlightMode.OFFBOARD: Phase.OFFBOARD,
    FlightMode.AUTO_LAND: Phase.LANDING,
}

# Mode reported in HEARTBEAT while a failsafe overrides the user's mode.
_FAILSAFE_MODE = {Phase.HOLD: FlightMode.AUTO_LOITER, Phase.LANDING: FlightMode.AUTO_LAND}

OffboardSetpoint = vehicle.VelocitySetpoint | vehicle.PositionSetpoint


@dataclass(frozen=True, slots=True)
class OffboardParams:
    """Timeouts [s] of the offboard watchdog."""

    hold_timeout: float = 0.5
    land_timeout: float = 2.0

    def __post_init__(self) -> None:
        if not 0 < self.hold_timeout <= self.land_timeout:
            raise ValueError(
                "OffboardParams: need 0 < hold_timeout <= land_timeout, got "
                f"{self.hold_timeout!r}, {self.land_timeout!r}"
            )


@dataclass(frozen=True, slots=True)
class SetpointReceived:
    """An offboard setpoint (world ENU) arrived at ``t`` [s]."""

    t: float
    setpoint: OffboardSetpoint


@dataclass(frozen=True, slots=True)
class Arm:
    t: float


@dataclass(frozen=True, slots=True)
class Disarm:
    t: float


@dataclass(frozen=True, slots=True)
class SetMode:
    """Request PX4 mode (``main_mode``, ``sub_mode``), raw values from the command."""

    t: float
    main_mode: int
    sub_mode: int = 0


@dataclass(frozen=True, slots=True)
class Land:
    t: float


@dataclass(frozen=True, slots=True)
class Tick:
    """Time passes; runs the watchdog."""

    t: float


@dataclass(frozen=True, slots=True)
class LandDetected:
    """The land detector reports the vehicle on the ground at ``t``."""

    t: float


Command = Arm | Disarm | SetMode | Land
Event = SetpointReceived | Command | Tick | LandDetected


@dataclass(frozen=True, slots=True)
class Counters:
    setpoints: int = 0
    commands: int = 0
    denied: int = 0  # commands not ACCEPTED
    watchdog_holds: int = 0
    watchdog_lands: int = 0


@dataclass(frozen=True, slots=True)
class OffboardState:
    phase: Phase = Phase.DISARMED
    mode: FlightMode = FlightMode.POSCTL  # the mode last accepted (the user's intention)
    epoch: int = 0  # incremented at every phase change: one hold / landing episode
    last_setpoint: OffboardSetpoint | None = None
    last_setpoint_t: float | None = None
    counters: Counters = field(default_factory=Counters)

    @property
    def armed(self) -> bool:
        return self.phase is not Phase.DISARMED

    @property
    def reported_mode(self) -> FlightMode:
        """Mode as PX4 would report it (failsafes show as AUTO_LOITER / AUTO_LAND)."""
        return _FAILSAFE_MODE.get(self.phase, self.mode)


def is_fresh(state: OffboardState, t: float, params: OffboardParams = OffboardParams()) -> bool:
    """True when a setpoint arrived less than ``hold_timeout`` before ``t``."""
    return state.last_setpoint_t is not None and t - state.last_setpoint_t < params.hold_timeout


def handle(
    state: OffboardState, event: Event, params: OffboardParams = OffboardParams()
) -> tuple[OffboardState, MavResult | None]:
    """Apply ``event``; returns the new state and the ack (commands only)."""
    if isinstance(event, SetpointReceived):
        return _on_setpoint(state, event), None
    if isinstance(event, Tick):
        return _on_tick(state, event.t, params), None
    if isinstance(event, LandDetected):
        if state.phase is Phase.LANDING:
            return _enter(replace(state, mode=FlightMode.AUTO_LAND), Phase.DISARMED), None
        return state, None
    if isinstance(event, Arm | Disarm | SetMode | Land):
        new, result = _on_command(state, event, params)
        new = _count(new, "commands")
        return (new if result is MavResult.ACCEPTED else _count(new, "denied")), result
    raise TypeError(f"unknown event {event!r}")


def _count(state: OffboardState, name: str) -> OffboardState:
    c = state.counters
    return replace(state, counters=replace(c, **{name: getattr(c, name) + 1}))


def _on_setpoint(state: OffboardState, event: SetpointReceived) -> OffboardState:
    new = replace(_count(state, "setpoints"), last_setpoint=event.setpoint, last_setpoint_t=event.t)
    return _enter(new, Phase.OFFBOARD) if new.phase is Phase.HOLD else new


def _on_tick(state: OffboardState, t: float, params: OffboardParams) -> OffboardState:
    if state.phase not in (Phase.OFFBOARD, Phase.HOLD) or state.last_setpoint_t is None:
        return state
    age = t - state.last_setpoint_t
    if state.phase is Phase.OFFBOARD and age >= params.hold_timeout:
        state = _enter(_count(state, "watchdog_holds"), Phase.HOLD)
    if state.phase is Phase.HOLD and age >= params.land_timeout:
        state = _enter(_count(state, "watchdog_lands"), Phase.LANDING)
    return state


def tick_due(state: OffboardState, params: OffboardParams = OffboardParams()) -> float:
    """A time before which no :class:`Tick` changes ``state`` (``math.inf``: none does);
    slightly early, never late: the watchdog's own test decides at it."""
    timeouts = {Phase.OFFBOARD: params.hold_timeout, Phase.HOLD: params.land_timeout}
    timeout = timeouts.get(state.phase)
    if state.last_setpoint_t is None or timeout is None:
        return math.inf
    due = state.last_setpoint_t + timeout
    return due - 1e-9 * max(1.0, abs(due))  # below any rounding of ``t - last >= timeout``


def _on_command(
    state: OffboardState, cmd: Command, params: OffboardParams
) -> tuple[OffboardState, MavResult]:
    if isinstance(cmd, Disarm):
        return _enter(state, Phase.DISARMED), MavResult.ACCEPTED
    if isinstance(cmd, Arm):  # arming enters the phase of the mode already set
        if state.armed:
            return state, MavResult.ACCEPTED
        mode: FlightMode | None = state.mode
    elif isinstance(cmd, Land):
        mode = FlightMode.AUTO_LAND
    else:
        mode = _MODE_BY_CODE.get((cmd.main_mode, cmd.sub_mode))
    if mode is None:
        return state, MavResult.DENIED
    if mode is FlightMode.OFFBOARD and not is_fresh(state, cmd.t, params):
        return state, MavResult.TEMPORARILY_REJECTED
    new = replace(state, mode=mode)
    if new.armed or isinstance(cmd, Arm):
        new = _enter(new, _ARMED_PHASE[mode])
    return new, MavResult.ACCEPTED


def _enter(state: OffboardState, phase: Phase) -> OffboardState:
    if phase is state.phase:
        return state
    return replace(state, phase=phase, epoch=state.epoch + 1)


class GuidanceKind(Enum):
    TRACK = "track"  # follow the offboard setpoint
    HOLD = "hold"  # hold the position latched at the start of the episode
    LAND = "land"  # land over the latched horizontal position
    IDLE = "idle"  # disarmed


_KIND_BY_PHASE = {
    Phase.DISARMED: GuidanceKind.IDLE,
    Phase.ARMED: GuidanceKind.HOLD,
    Phase.OFFBOARD: GuidanceKind.TRACK,
    Phase.HOLD: GuidanceKind.HOLD,
    Phase.LANDING: GuidanceKind.LAND,
}


@dataclass(frozen=True, slots=True)
class Guidance:
    """What the dynamics should track: ``kind``, the episode ``epoch`` and, for TRACK, the
    offboard ``setpoint`` (world ENU)."""

    kind: GuidanceKind
    epoch: int
    setpoint: OffboardSetpoint | None = None


@dataclass(frozen=True, slots=True)
class Latch:
    """The vehicle setpoint chosen for one HOLD or LANDING episode."""

    kind: GuidanceKind
    epoch: int
    setpoint: vehicle.Setpoint


def guidance(state: OffboardState) -> Guidance:
    """What the dynamics should track now."""
    kind = _KIND_BY_PHASE[state.phase]
    if kind is GuidanceKind.TRACK:
        if state.last_setpoint is None:  # OFFBOARD is entered only with a fresh setpoint
            raise AssertionError("OFFBOARD without a setpoint")
        return Guidance(kind, state.epoch, state.last_setpoint)
    return Guidance(kind, state.epoch)


def vehicle_setpoint(
    g: Guidance, vstate: vehicle.VehicleState, latch: Latch | None
) -> tuple[vehicle.Setpoint, Latch | None]:
    """The :mod:`world.vehicle` setpoint for guidance ``g`` at vehicle state ``vstate``."""
    if g.kind is GuidanceKind.TRACK:
        assert g.setpoint is not None
        return g.setpoint, None
    if g.kind is GuidanceKind.IDLE:
        return vehicle.IdleSetpoint(), None
    if latch is not None and latch.kind is g.kind and latch.epoch == g.epoch:
        return latch.setpoint, latch
    latch_here = vehicle.hold_here if g.kind is GuidanceKind.HOLD else vehicle.land_here
    sp = latch_here(vstate)
    return sp, Latch(g.kind, g.epoch, sp)
