"""The messages that cross a process boundary, as plain frozen dataclasses (no encoding).

:mod:`deploy.base.wire` owns their encoding, validation and keys, and re-exports every name
defined here (processes use ``wire.Pose``, ...).  Times are [s, fleet clock] unless noted;
positions and velocities [m], [m/s], world frame ENU.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final, TypeAlias

from agent.core.row import CloudRow


@dataclass(frozen=True, slots=True)
class NoRow:
    """Agent ``agent`` has not written a row yet."""

    agent: int


@dataclass(frozen=True, slots=True)
class WriteAck:
    """The cloud's verdict on a ``RowUpload``, sent only once the row is committed to disk;
    ``reason``: ``"stored"``, ``"duplicate"`` or the rejection reason (``"stale"``, ...)."""

    agent: int
    tau: float
    accepted: bool
    reason: str


@dataclass(frozen=True, slots=True)
class ErrorReply:
    """A refusal: the body of a :class:`CloudReply`, or a Zenoh ``reply_err`` payload;
    ``reason`` is a wire ``REASONS`` code or a service-specific one."""

    reason: str
    detail: str


@dataclass(frozen=True, slots=True)
class RowRequest:
    """Agent i asks for the row of ``agent`` (its own or its neighbour's, i mod N + 1);
    ``req``, the asker's request number, is echoed in the :class:`CloudReply`."""

    req: int
    agent: int


@dataclass(frozen=True, slots=True)
class RowUpload:
    """Agent i's acknowledged write of its own ``row``."""

    req: int
    row: CloudRow


@dataclass(frozen=True, slots=True)
class RingState:
    """The ring's membership as the cloud keeps it (:class:`agent.core.membership.Ring`): the
    agents on the ring, in increasing order, under ``version`` (one more at every change)."""

    version: int
    members: tuple[int, ...]


@dataclass(frozen=True, slots=True)
class CloudReply:
    """The cloud's answer to request ``req``: the row or ``NoRow`` (``RowRequest``), the
    ``WriteAck`` (``RowUpload``) or an ``ErrorReply``; ``ring``: the cloud's ring when it
    answered, so that an agent that missed its push learns it at its next access (None: not
    said)."""

    req: int
    body: CloudRow | NoRow | WriteAck | ErrorReply
    ring: RingState | None = None


@dataclass(frozen=True, slots=True)
class Pose:
    """Motion-capture pose of vehicle ``agent`` at capture time ``t``; ``seq`` counts the
    samples of its stream."""

    agent: int
    t: float
    x: float
    y: float
    z: float
    seq: int


@dataclass(frozen=True, slots=True)
class BearingRequest:
    """Agent ``agent`` measures at time ``t``."""

    agent: int
    t: float


@dataclass(frozen=True, slots=True)
class Bearing:
    """The unit vector ``(phi_x, phi_y)`` from agent ``agent`` to the target at time ``t``."""

    agent: int
    t: float
    phi_x: float
    phi_y: float


@dataclass(frozen=True, slots=True)
class ClockReading:
    """The world's mission time ``t`` when it answered."""

    t: float


@dataclass(frozen=True, slots=True)
class VelocityCommand:
    """Velocity set-point of agent ``agent`` computed at ``t`` from the pose of time
    ``pose_t`` (``t - pose_t``: the agent's processing latency)."""

    agent: int
    t: float
    vx: float
    vy: float
    vz: float
    seq: int
    pose_t: float


@dataclass(frozen=True, slots=True)
class VehicleStatus:
    """Status of one vehicle as its radio bridge sees it.

    ``link_ok``: heard within the last 1.5 s; ``acks``, ``heartbeats``, ``setpoints_sent``:
    since start.  ``stream`` (:data:`STREAM_STATES`): ``"fresh"`` while the agent's commands
    arrive, ``"holding"`` once 0.3 s stale (zero-velocity hold), ``"stopped"`` from 2 s (the
    vehicle's failsafe acts), ``"waiting"`` before the first command; ``stream_since``: when it
    entered that state (for ``"holding"``: when the last command went stale).
    """

    agent: int
    t: float
    armed: bool
    mode: str
    link_ok: bool
    setpoints_sent: int
    acks: int
    heartbeats: int
    stream: str
    stream_since: float


def status_says(status: VehicleStatus) -> tuple[bool, bool, str, str, float]:
    """What a status tells the agents (link, armed, mode, stream, since when): the radio
    publishes a status, and the agents pass one on, only when this changes."""
    return (status.link_ok, status.armed, status.mode, status.stream, status.stream_since)


@dataclass(frozen=True, slots=True)
class AgentTelemetry:
    """State report of one agent's controller: target estimate ``x_hat, y_hat`` [m], eq. (9);
    ``beta_hat`` [rad], eq. (12); ``omega`` [rad/s], eq. (8a); next cloud access ``tau_next``;
    next measurement ``t_next_meas``, eq. (13) (-1: none, the agent holds still)."""

    agent: int
    t: float
    x_hat: float
    y_hat: float
    beta_hat: float
    omega: float
    tau_next: float
    t_next_meas: float
    accesses: int
    measurements: int


STREAM_STATES: Final = frozenset({"waiting", "fresh", "holding", "stopped"})

# neighbour_held: the neighbour's radio holds its vehicle (stale commands); vehicle_held: the
# own vehicle stopped following the commands (rows say omega = 0); *_follows: again
_LIFECYCLE: Final = ("start", "stop", "access", "measurement", "timeout", "write_rejected", "error")
_NEIGHBOUR: Final = ("neighbour_left", "neighbour_joined", "neighbour_held", "neighbour_follows")
_VEHICLE: Final = ("vehicle", "vehicle_held", "vehicle_follows")
_RING: Final = ("ring",)  # the agent took a new ring of the cloud's (docs/MEMBERSHIP.md)
_REFUSED: Final = ("refused",)  # an input failed a plausibility check (deploy.base.plausibility)
EVENT_KINDS: Final = frozenset((*_LIFECYCLE, *_NEIGHBOUR, *_VEHICLE, *_RING, *_REFUSED))


@dataclass(frozen=True, slots=True)
class AgentEvent:
    """A discrete event of one agent at time ``t``; ``kind`` is one of :data:`EVENT_KINDS`."""

    agent: int
    t: float
    kind: str
    detail: str


MetricValue: TypeAlias = bool | int | float | str


@dataclass(frozen=True, slots=True)
class Metrics:
    """Counters and gauges of process ``name`` of kind ``role`` at ``t`` [s, wall clock]."""

    role: str
    name: str
    t: float
    values: Mapping[str, MetricValue]


_CloudMessage: TypeAlias = CloudRow | NoRow | WriteAck | ErrorReply
_AccessMessage: TypeAlias = RowRequest | RowUpload | CloudReply | RingState
_WorldMessage: TypeAlias = Pose | BearingRequest | Bearing | ClockReading
_FleetMessage: TypeAlias = VelocityCommand | VehicleStatus | AgentTelemetry | AgentEvent | Metrics
Message: TypeAlias = _CloudMessage | _AccessMessage | _WorldMessage | _FleetMessage
