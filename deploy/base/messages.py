"""The messages that cross a process boundary, as plain frozen dataclasses (no encoding).

Their encoding, validation, schema version and key expressions are in :mod:`deploy.base.wire`,
which re-exports every name defined here: processes use them as ``wire.Pose``,
``wire.CloudReply``, ...; this module exists so that each of the two stays short.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final, TypeAlias

from agent.core.row import CloudRow


@dataclass(frozen=True, slots=True)
class NoRow:
    """Agent ``agent`` has not written a row yet (a reply on ``{p}/cloud/row/{agent}``, or the
    body of a :class:`CloudReply`)."""

    agent: int


@dataclass(frozen=True, slots=True)
class WriteAck:
    """The cloud's verdict on a ``RowUpload``, sent only after the row is committed to disk.

    Attributes:
        agent: writer of the row.
        tau: ``tau`` of the row that was written [s].
        accepted: True if the row is (now) the stored row of ``agent``.
        reason: ``"stored"``, ``"duplicate"`` (identical row already stored), or the rejection
            reason (``"stale"``, ``"conflict"``, ``"bad_agent"``, ``"key_mismatch"``, ...).
    """

    agent: int
    tau: float
    accepted: bool
    reason: str


@dataclass(frozen=True, slots=True)
class ErrorReply:
    """A refusal: the body of a :class:`CloudReply`, or the payload of a Zenoh ``reply_err`` to
    a row query that names no agent of the fleet.

    Attributes:
        reason: a :data:`REASONS` code, or a service-specific code.
        detail: human-readable description.
    """

    reason: str
    detail: str


@dataclass(frozen=True, slots=True)
class RowRequest:
    """On ``{p}/cloud/req/{i}``: agent i asks for the row of agent ``agent``.

    Attributes:
        req: the asker's request number, echoed in the :class:`CloudReply`.
        agent: whose row (the neighbour's, i mod N + 1; or i's own).
    """

    req: int
    agent: int


@dataclass(frozen=True, slots=True)
class RowUpload:
    """On ``{p}/cloud/req/{i}``: agent i's acknowledged write of its own ``row``."""

    req: int
    row: CloudRow


@dataclass(frozen=True, slots=True)
class CloudReply:
    """On ``{p}/cloud/rep/{i}``: the cloud's answer to agent i's request ``req``.

    ``body``: the row or ``NoRow`` for a ``RowRequest``; the ``WriteAck`` (sent once the row is
    committed) for a ``RowUpload``; an ``ErrorReply`` for a request the cloud refuses.
    """

    req: int
    body: CloudRow | NoRow | WriteAck | ErrorReply


@dataclass(frozen=True, slots=True)
class Pose:
    """Motion-capture pose of one vehicle.

    Attributes:
        agent: vehicle index.
        t: capture time [s, fleet clock].
        x, y, z: position [m; world frame ENU].
        seq: sample counter of this vehicle's pose stream.
    """

    agent: int
    t: float
    x: float
    y: float
    z: float
    seq: int


@dataclass(frozen=True, slots=True)
class BearingRequest:
    """Query on ``{p}/world/bearing/{agent}``: agent ``agent`` measures at time ``t`` [s]."""

    agent: int
    t: float


@dataclass(frozen=True, slots=True)
class Bearing:
    """Bearing of the target seen from agent ``agent`` at time ``t`` [s].

    ``(phi_x, phi_y)`` is a unit vector [world frame ENU] from the agent to the target.
    """

    agent: int
    t: float
    phi_x: float
    phi_y: float


@dataclass(frozen=True, slots=True)
class ClockReading:
    """Reply on ``{p}/world/clock/{i}``: the world's mission time ``t`` [s] when it answered."""

    t: float


@dataclass(frozen=True, slots=True)
class VelocityCommand:
    """Velocity set-point from agent ``agent`` to its radio bridge.

    Attributes:
        agent: vehicle index.
        t: time the command was computed [s, fleet clock].
        vx, vy, vz: velocity [m/s; world frame ENU].
        seq: command counter.
        pose_t: time stamp of the pose the command was computed from [s]; ``t - pose_t`` is
            the agent's processing latency.
    """

    agent: int
    t: float
    vx: float
    vy: float
    vz: float
    seq: int
    pose_t: float


@dataclass(frozen=True, slots=True)
class VehicleStatus:
    """Status of one vehicle as seen by its radio bridge.

    Attributes:
        agent: vehicle index.
        t: time of the report [s, fleet clock].
        armed: vehicle armed.
        mode: flight mode name as reported by the vehicle (e.g. ``"OFFBOARD"``).
        link_ok: the vehicle was heard (heartbeat or telemetry) within the last 1.5 s.
        setpoints_sent: set-points sent since start.
        acks: acknowledgements (COMMAND_ACK or equivalent) received since start.
        heartbeats: heartbeats received since start.
        stream: what the radio streams to the vehicle (``STREAM_STATES``): ``"fresh"`` while
            the agent's commands arrive, ``"holding"`` once they are 0.3 s stale (zero-velocity
            hold), ``"stopped"`` from 2 s (the vehicle's failsafe acts), ``"waiting"`` before
            the first command.  Not ``"fresh"``: the vehicle does not follow its agent, which
            may not be able to tell the cloud (agent/shell.py, ``on_neighbour_vehicle``).
        stream_since: when the stream entered that state [s, the radio's fleet clock]; for
            ``"holding"`` the instant the last command went stale, i.e. when the vehicle was
            told to stand still.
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
    """What a vehicle's status tells the agents (what ``AgentShell.on_vehicle`` and
    ``on_neighbour_vehicle`` decide from: link, armed, mode, stream and since when); its
    counters and its time are for the radio's other readers.  The radio publishes a status
    when this changes, and the agents pass on only those that change it."""
    return (status.link_ok, status.armed, status.mode, status.stream, status.stream_since)


@dataclass(frozen=True, slots=True)
class AgentTelemetry:
    """Periodic state report of one agent's controller.

    Attributes:
        agent: agent index i.
        t: time of the report [s, fleet clock].
        x_hat, y_hat: target position estimate [m; world frame ENU], eq. (9).
        beta_hat: estimated counterclockwise angle to the neighbour [rad], eq. (12).
        omega: angular speed in use [rad/s], eq. (8a).
        tau_next: next scheduled cloud access [s].
        t_next_meas: next scheduled bearing measurement [s], eq. (13); -1 for none (the
            agent holds still, so (13) never fires).
        accesses: cloud accesses since start.
        measurements: bearing measurements since start.
    """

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
"""``VehicleStatus.stream``: the radio's command watchdog (radio/watchdog.py, ``Stream``)."""

EVENT_KINDS: Final = frozenset(
    {
        "start",
        "stop",
        "access",
        "measurement",
        "timeout",
        "write_rejected",
        "error",
        "neighbour_left",
        "neighbour_joined",
        "neighbour_held",  # the neighbour's radio holds its vehicle: its commands are stale
        "neighbour_follows",  # its commands reach its radio again
        "vehicle",
        "vehicle_held",  # the vehicle stopped following the commands: rows say omega = 0
        "vehicle_follows",  # it follows them again
    }
)


@dataclass(frozen=True, slots=True)
class AgentEvent:
    """A discrete event of one agent at time ``t`` [s]; ``kind`` is one of :data:`EVENT_KINDS`."""

    agent: int
    t: float
    kind: str
    detail: str


MetricValue: TypeAlias = bool | int | float | str


@dataclass(frozen=True, slots=True)
class Metrics:
    """Counters and gauges of one process, published on ``{p}/metrics/{role}/{name}``.

    Attributes:
        role: process role (``"cloud"``, ``"agent"``, ...).
        name: process name within the role.
        t: time of the snapshot [s, wall clock].
        values: metric name -> value (finite numbers, booleans or short strings).
    """

    role: str
    name: str
    t: float
    values: Mapping[str, MetricValue]


Message: TypeAlias = (
    CloudRow
    | NoRow
    | WriteAck
    | ErrorReply
    | RowRequest
    | RowUpload
    | CloudReply
    | Pose
    | BearingRequest
    | Bearing
    | ClockReading
    | VelocityCommand
    | VehicleStatus
    | AgentTelemetry
    | AgentEvent
    | Metrics
)
