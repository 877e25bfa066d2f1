"""The one wire schema of circumnav: every byte that crosses a process boundary.

This module owns the Zenoh key expressions (as string functions), the message types, their
msgpack encoding, the schema version and the single :class:`WireError`. It imports neither
zenoh nor any socket library, so it is testable on its own and every process folder can
import it.

Encoding. A message is a msgpack map ``{"v": SCHEMA_VERSION, "k": kind, <field>: <value>,
...}`` with exactly the fields of its dataclass. Floats are float64; ``CloudRow.phi_hat`` is a
2-list. Decoding is strict: unknown or missing fields, wrong types, non-finite floats,
out-of-range integers, bearings that are not unit vectors and payloads larger than
:data:`MAX_PAYLOAD` raise :class:`WireError` with a reason code from :data:`REASONS`. What
:func:`decode` returns is valid, and the core trusts it. :func:`encode` applies the same
checks, so a process never sends what its peers would reject; a :class:`WireError` from
:func:`encode` is a bug in the caller.

Key space (``p = prefix(fleet)`` = ``circumnav/<fleet>``; ``i`` is an agent index, 1-based):

* ``{p}/cloud/row/{i}``: storage. A get returns the stored ``CloudRow``, or ``NoRow(i)`` for
  an agent without a row (never a block); a put is an unacknowledged ``CloudRow`` write.
* ``{p}/cloud/write/{i}``: acknowledged write, a get whose payload is a ``CloudRow``; the reply
  is a ``WriteAck`` sent once the row is durable, or an ``ErrorReply`` (reply_err) for junk.
* ``{p}/cloud/req/{i}`` and ``{p}/cloud/rep/{i}``: agent i's access channel, what agents use.
  Agent i publishes a ``RowRequest`` (read its neighbour's row) or a ``RowUpload`` (the
  acknowledged write of its own row) on ``req/{i}``; the cloud publishes the ``CloudReply``
  carrying the same ``req`` number on ``rep/{i}``: the row or ``NoRow``, the ``WriteAck`` once
  the row is durable, or an ``ErrorReply``.  Same rules and the same store as the two keys
  above, at one Zenoh message each way instead of a query, its reply and its final message
  (docs/RUNTIME.md).  The cloud serves on ``req/{i}`` only agent i's own row and its
  neighbour's (i mod N + 1): the key says who asks, and the access control lets only agent i
  publish there.
* ``{p}/mocap/pose/{i}``: ``Pose``, published by the world at 100 Hz.
* ``{p}/world/bearing/{i}``: queryable, query payload ``BearingRequest``, reply ``Bearing``.
* ``{p}/world/clock/{i}``: queryable, no payload, reply ``ClockReading``: the world's mission
  time, the fleet's time reference (agent i synchronises to it, :mod:`agent.clock_sync`).
* ``{p}/radio/cmd/{i}``: ``VelocityCommand``, agent -> radio bridge.
* ``{p}/fast/pose/{i}`` and ``{p}/fast/cmd/{radio}``: ``FastAddress``, with
  ``fastpath.enabled``: where agent i takes its poses, and radio ``radio`` its agents'
  commands, as UDP datagrams (each one encoded ``Pose`` or ``VelocityCommand``, as on the
  keys above).  The world then publishes on ``mocap/pose/{i}`` only ``fastpath.watch_hz``
  poses a second of a vehicle whose agent has an address, and an agent sends its commands on
  ``radio/cmd/{i}`` only until it knows its radio's address (``agent.fast``).
* ``{p}/fast/cloud``: ``FastAddress``, with ``fastpath.enabled`` and ``fastpath.cloud``: where
  the cloud takes the access channel as datagrams.  Agent i sends each ``RowRequest`` or
  ``RowUpload`` there inside a ``FastRequest`` (the datagram has no key to say who asks), and
  the cloud answers the ``CloudReply`` to the datagram's source, under the same rules as on
  ``cloud/req/{i}``; until an agent knows the address it uses ``cloud/req/{i}``.
* ``{p}/radio/status/{i}``: ``VehicleStatus``, radio bridge -> anyone.
* ``{p}/agent/telemetry/{i}``: ``AgentTelemetry``; ``{p}/agent/event/{i}``: ``AgentEvent``.
* ``{p}/alive/{role}/{name}``: liveliness tokens (no payload).
* ``{p}/metrics/{role}/{name}``: ``Metrics``, about once a second.

A cloud access of agent i (Section III of the paper) is two round trips: download the
neighbour's row, then upload the own row, acknowledged.  The agents do it on their access
channel (``RowRequest`` for row i % N + 1, then ``RowUpload``); with Zenoh's storage
semantics the same access is a get on ``row_key(p, i % N + 1)`` (optionally with the selector
parameter ``reader=i`` for the cloud's access log, see :func:`row_selector`), then a get on
``write_key(p, i)``, which is what other Zenoh tools use. A get on ``row_key(p, "*")`` returns
one reply per agent of the fleet: its row, or ``NoRow``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Final, TypeAlias

import msgpack

from agent.core.row import CloudRow

SCHEMA_VERSION: Final = 2
MAX_PAYLOAD: Final = 4096
"""Largest accepted encoded message [bytes]."""
AGENT_MAX: Final = 9999
"""Largest agent index the wire accepts; a fleet of N agents uses 1..N."""
UNIT_TOL: Final = 1e-6
"""Tolerance on | |phi| - 1 | for bearing vectors."""
STR_MAX: Final = 256
"""Longest accepted text field [characters]."""
METRICS_MAX: Final = 64
"""Most entries in one ``Metrics.values``."""
INT_MAX: Final = 2**63 - 1
READER_PARAM: Final = "reader"
"""Selector parameter naming the agent that reads a row (for the cloud's access log)."""

REASONS: Final = frozenset(
    {
        "undecodable",  # not msgpack, trailing bytes, bad UTF-8, extension types
        "too_large",  # payload, text or map larger than its cap
        "not_a_map",  # the top-level value is not a map
        "schema_version",  # "v" missing or not SCHEMA_VERSION
        "unknown_kind",  # "k" missing or not a known message kind
        "wrong_kind",  # a valid message, but not the expected one
        "missing_field",
        "unknown_field",
        "wrong_type",  # a field of the wrong type
        "non_finite",  # NaN or infinity
        "out_of_range",  # integer outside its range, unknown enumeration value
        "bad_agent",  # agent index not an integer in 1..AGENT_MAX
        "not_unit",  # a bearing vector whose norm is not 1 within UNIT_TOL
        "bad_key",  # a key expression that is not of the expected form
    }
)


class WireError(Exception):
    """Bytes or a key that do not follow this schema.

    Attributes:
        reason: a code from :data:`REASONS`, suitable as a counter name.
        detail: human-readable description naming the offending field.
    """

    def __init__(self, reason: str, detail: str = "") -> None:
        if reason not in REASONS:
            raise ValueError(f"unknown WireError reason {reason!r}")
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


# --------------------------------------------------------------------------- messages


@dataclass(frozen=True, slots=True)
class NoRow:
    """Reply on ``{p}/cloud/row/{agent}``: agent ``agent`` has not written a row yet."""

    agent: int


@dataclass(frozen=True, slots=True)
class WriteAck:
    """Reply to an acknowledged write, sent only after the row is committed to disk.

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
    """Error reply (Zenoh ``reply_err``) to a request that could not be understood.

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
class FastRequest:
    """A datagram to the cloud's fast-path address (``{p}/fast/cloud``): agent ``asker``'s
    ``request``, as it would publish it on ``{p}/cloud/req/{asker}``.  The reply is a
    :class:`CloudReply` datagram to the sender's address."""

    asker: int
    request: RowRequest | RowUpload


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
class FastAddress:
    """Where a process takes its fast-path datagrams (``fastpath.enabled``): published by
    agent i on ``{p}/fast/pose/{i}`` (the world sends its poses there) and by a radio on
    ``{p}/fast/cmd/{radio}`` (its agents send their commands there), at start and once a
    second.  ``host``: an IPv4 address or a host name; ``port``: a UDP port."""

    host: str
    port: int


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
    | FastRequest
    | CloudReply
    | Pose
    | BearingRequest
    | Bearing
    | ClockReading
    | FastAddress
    | VelocityCommand
    | VehicleStatus
    | AgentTelemetry
    | AgentEvent
    | Metrics
)

# --------------------------------------------------------------------------- field checks
# A check takes (field name, value) and returns the normalized value or raises WireError.

_Check: TypeAlias = Callable[[str, Any], Any]


def _agent(name: str, v: Any) -> int:
    if type(v) is not int or not 1 <= v <= AGENT_MAX:
        raise WireError("bad_agent", f"{name}={v!r} is not an agent index in 1..{AGENT_MAX}")
    return v


def _float(name: str, v: Any) -> float:
    if type(v) not in (float, int):
        raise WireError("wrong_type", f"{name} must be a number, got {type(v).__name__}")
    f = float(v)
    if not math.isfinite(f):
        raise WireError("non_finite", f"{name}={v!r}")
    return f


def _count(name: str, v: Any) -> int:
    if type(v) is not int:
        raise WireError("wrong_type", f"{name} must be an integer, got {type(v).__name__}")
    if not 0 <= v <= INT_MAX:
        raise WireError("out_of_range", f"{name}={v} is not in 0..2**63-1")
    return v


def _port(name: str, v: Any) -> int:
    if type(v) is not int:
        raise WireError("wrong_type", f"{name} must be an integer, got {type(v).__name__}")
    if not 1 <= v <= 65535:
        raise WireError("out_of_range", f"{name}={v} is not a port in 1..65535")
    return v


def _bool(name: str, v: Any) -> bool:
    if type(v) is not bool:
        raise WireError("wrong_type", f"{name} must be a boolean, got {type(v).__name__}")
    return v


def _str(name: str, v: Any) -> str:
    if type(v) is not str:
        raise WireError("wrong_type", f"{name} must be a string, got {type(v).__name__}")
    if len(v) > STR_MAX:
        raise WireError("too_large", f"{name} has {len(v)} characters (max {STR_MAX})")
    return v


def _stream_state(name: str, v: Any) -> str:
    s = _str(name, v)
    if s not in STREAM_STATES:
        raise WireError("out_of_range", f"{name}={s!r} is not one of {sorted(STREAM_STATES)}")
    return s


def _event_kind(name: str, v: Any) -> str:
    s = _str(name, v)
    if s not in EVENT_KINDS:
        raise WireError("out_of_range", f"{name}={s!r} is not one of {sorted(EVENT_KINDS)}")
    return s


def _unit(name: str, x: float, y: float) -> None:
    if abs(math.hypot(x, y) - 1.0) > UNIT_TOL:
        raise WireError("not_unit", f"{name}=({x!r}, {y!r}) has norm {math.hypot(x, y)!r}")


def _unit2(name: str, v: Any) -> tuple[float, float]:
    if type(v) not in (list, tuple) or len(v) != 2:
        raise WireError("wrong_type", f"{name} must be a list of 2 numbers")
    x, y = v
    if not (type(x) is float and type(y) is float and math.isfinite(x) and math.isfinite(y)):
        x, y = _float(f"{name}[0]", x), _float(f"{name}[1]", y)  # names built only here
    _unit(name, x, y)
    return (x, y)


def _metric_values(name: str, v: Any) -> Mapping[str, MetricValue]:
    if not isinstance(v, Mapping):
        raise WireError("wrong_type", f"{name} must be a map")
    if len(v) > METRICS_MAX:
        raise WireError("too_large", f"{name} has {len(v)} entries (max {METRICS_MAX})")
    out: dict[str, MetricValue] = {}
    for key, val in v.items():
        k = _str(f"{name} key", key)
        if type(val) is bool:
            out[k] = val
        elif type(val) is str:
            out[k] = _str(f"{name}[{k}]", val)
        elif type(val) is int:
            if not -INT_MAX - 1 <= val <= INT_MAX:
                raise WireError("out_of_range", f"{name}[{k}]={val} does not fit 64 bits")
            out[k] = val
        else:
            out[k] = _float(f"{name}[{k}]", val)
    return MappingProxyType(out)


def _nested(*classes: type) -> _Check:
    """Check of a field holding a message of one of ``classes``: an instance when encoding,
    its map (with its own ``"v"`` and ``"k"``) when decoding."""

    def check(name: str, v: Any) -> Any:
        if isinstance(v, classes):
            return v
        if type(v) is not dict:
            raise WireError("wrong_type", f"{name} must be a message map")
        msg = _from_obj(v)
        if not isinstance(msg, classes):
            kinds = ", ".join(repr(_BY_CLASS[c].kind) for c in classes)
            raise WireError("wrong_kind", f"{name} is {v.get('k')!r}, expected one of {kinds}")
        return msg

    return check


def _bearing_unit(msg: Bearing) -> None:
    _unit("phi", msg.phi_x, msg.phi_y)


@dataclass(frozen=True, slots=True)
class _Schema:
    kind: str
    cls: type
    fields: tuple[tuple[str, _Check], ...]
    post: Callable[[Any], None] | None = None


_SCHEMAS: Final = (
    _Schema(
        "row",
        CloudRow,
        (
            ("agent", _agent),
            ("tau", _float),
            ("phi_hat", _unit2),
            ("omega", _float),
            ("tau_next", _float),
        ),
    ),
    _Schema("no_row", NoRow, (("agent", _agent),)),
    _Schema(
        "write_ack",
        WriteAck,
        (("agent", _agent), ("tau", _float), ("accepted", _bool), ("reason", _str)),
    ),
    _Schema("error", ErrorReply, (("reason", _str), ("detail", _str))),
    _Schema("row_request", RowRequest, (("req", _count), ("agent", _agent))),
    _Schema("row_upload", RowUpload, (("req", _count), ("row", _nested(CloudRow)))),
    _Schema(
        "fast_request",
        FastRequest,
        (("asker", _agent), ("request", _nested(RowRequest, RowUpload))),
    ),
    _Schema(
        "cloud_reply",
        CloudReply,
        (("req", _count), ("body", _nested(CloudRow, NoRow, WriteAck, ErrorReply))),
    ),
    _Schema(
        "pose",
        Pose,
        (
            ("agent", _agent),
            ("t", _float),
            ("x", _float),
            ("y", _float),
            ("z", _float),
            ("seq", _count),
        ),
    ),
    _Schema("bearing_request", BearingRequest, (("agent", _agent), ("t", _float))),
    _Schema(
        "bearing",
        Bearing,
        (("agent", _agent), ("t", _float), ("phi_x", _float), ("phi_y", _float)),
        _bearing_unit,
    ),
    _Schema("clock", ClockReading, (("t", _float),)),
    _Schema("fast_address", FastAddress, (("host", _str), ("port", _port))),
    _Schema(
        "velocity_command",
        VelocityCommand,
        (
            ("agent", _agent),
            ("t", _float),
            ("vx", _float),
            ("vy", _float),
            ("vz", _float),
            ("seq", _count),
            ("pose_t", _float),
        ),
    ),
    _Schema(
        "vehicle_status",
        VehicleStatus,
        (
            ("agent", _agent),
            ("t", _float),
            ("armed", _bool),
            ("mode", _str),
            ("link_ok", _bool),
            ("setpoints_sent", _count),
            ("acks", _count),
            ("heartbeats", _count),
            ("stream", _stream_state),
            ("stream_since", _float),
        ),
    ),
    _Schema(
        "agent_telemetry",
        AgentTelemetry,
        (
            ("agent", _agent),
            ("t", _float),
            ("x_hat", _float),
            ("y_hat", _float),
            ("beta_hat", _float),
            ("omega", _float),
            ("tau_next", _float),
            ("t_next_meas", _float),
            ("accesses", _count),
            ("measurements", _count),
        ),
    ),
    _Schema(
        "agent_event",
        AgentEvent,
        (("agent", _agent), ("t", _float), ("kind", _event_kind), ("detail", _str)),
    ),
    _Schema(
        "metrics",
        Metrics,
        (("role", _str), ("name", _str), ("t", _float), ("values", _metric_values)),
    ),
)
_BY_CLASS: Final[dict[type, _Schema]] = {s.cls: s for s in _SCHEMAS}
_BY_KIND: Final[dict[str, _Schema]] = {s.kind: s for s in _SCHEMAS}
_KEYS: Final[dict[str, frozenset[str]]] = {
    s.kind: frozenset({"v", "k", *(name for name, _ in s.fields)}) for s in _SCHEMAS
}
_SCALARS: Final = frozenset({bool, int, float, str})
MESSAGE_TYPES: Final = tuple(s.cls for s in _SCHEMAS)
"""Every message class, in schema order."""


def kind_of(cls: type) -> str:
    """The ``"k"`` tag of message class ``cls``."""
    return _BY_CLASS[cls].kind


# --------------------------------------------------------------------------- encode / decode


def _ext_hook(code: int, data: bytes) -> Any:
    raise ValueError(f"msgpack extension type {code} is not part of the schema")


def _to_obj(msg: Message) -> dict[str, Any]:
    schema = _BY_CLASS.get(type(msg))
    if schema is None:
        raise TypeError(f"{type(msg).__name__} is not a wire message")
    out: dict[str, Any] = {"v": SCHEMA_VERSION, "k": schema.kind}
    for name, check in schema.fields:
        value = check(name, getattr(msg, name))
        t = type(value)
        if t in _SCALARS:
            pass
        elif t is tuple:
            value = list(value)
        elif t in _BY_CLASS:  # a nested message (_nested)
            value = _to_obj(value)
        elif isinstance(value, Mapping):
            value = dict(value)
        out[name] = value
    if schema.post is not None:
        schema.post(msg)
    return out


def encode(msg: Message) -> bytes:
    """Encode ``msg`` as one msgpack map; raises :class:`WireError` if ``msg`` is invalid."""
    data: bytes = msgpack.packb(_to_obj(msg), use_bin_type=True)
    if len(data) > MAX_PAYLOAD:
        raise WireError("too_large", f"{_BY_CLASS[type(msg)].kind} encodes to {len(data)} bytes")
    return data


_REPLY_HEAD: Final = b"\x84" + b"".join(
    msgpack.packb(x) for x in ("v", SCHEMA_VERSION, "k", "cloud_reply", "req")
)
_REPLY_BODY: Final = msgpack.packb("body")


def encode_cloud_reply(req: int, body: bytes) -> bytes:
    """``encode(CloudReply(req, b))`` given ``body = encode(b)``, byte for byte: the cloud
    keeps each stored row encoded once and splices it into every reply that serves it."""
    return b"".join((_REPLY_HEAD, msgpack.packb(_count("req", req)), _REPLY_BODY, body))


def decode(data: bytes | bytearray | memoryview, expected: type | None = None) -> Any:
    """Decode and validate one message.

    Args:
        data: the received payload.
        expected: the message class the caller expects, or None to accept any kind.

    Returns:
        an instance of ``expected`` (or of any message class if ``expected`` is None).

    Raises:
        WireError: the bytes do not follow the schema; ``reason`` says why.
    """
    if expected is not None and expected not in _BY_CLASS:
        raise TypeError(f"{expected!r} is not a wire message class")
    if len(data) > MAX_PAYLOAD:
        raise WireError("too_large", f"payload of {len(data)} bytes (max {MAX_PAYLOAD})")
    try:
        raw = data if type(data) is bytes else bytes(data)
        obj = msgpack.unpackb(raw, raw=False, strict_map_key=True, ext_hook=_ext_hook)
    except (ValueError, TypeError, msgpack.UnpackException) as exc:
        raise WireError("undecodable", str(exc)) from None
    if type(obj) is not dict:
        raise WireError("not_a_map", f"top-level value is {type(obj).__name__}")
    return _from_obj(obj, expected)


def _from_obj(obj: dict[Any, Any], expected: type | None = None) -> Any:
    """The message of a decoded msgpack map, validated (and of class ``expected``)."""
    if type(obj.get("v")) is not int or obj["v"] != SCHEMA_VERSION:
        raise WireError("schema_version", f"v={obj.get('v')!r}, expected {SCHEMA_VERSION}")
    kind = obj.get("k")
    schema = _BY_KIND.get(kind) if type(kind) is str else None
    if schema is None:
        raise WireError("unknown_kind", f"k={kind!r}")
    if expected is not None and schema.cls is not expected:
        raise WireError("wrong_kind", f"got {kind!r}, expected {_BY_CLASS[expected].kind!r}")
    if len(obj) != len(schema.fields) + 2 or not obj.keys() <= _KEYS[kind]:
        extra = sorted(str(k) for k in obj.keys() - _KEYS[kind])
        if extra:
            raise WireError("unknown_field", f"{kind}: {', '.join(extra)}")
    values = []
    for name, check in schema.fields:
        if name not in obj:
            raise WireError("missing_field", f"{kind}.{name}")
        values.append(check(name, obj[name]))
    msg = schema.cls(*values)
    if schema.post is not None:
        schema.post(msg)
    return msg


# --------------------------------------------------------------------------- key expressions

_CHUNK = re.compile(r"[A-Za-z0-9_.-]+")


def _chunk(what: str, s: str) -> str:
    if not isinstance(s, str) or _CHUNK.fullmatch(s) is None:
        raise ValueError(f"{what} {s!r} must match [A-Za-z0-9_.-]+")
    return s


def _agent_chunk(i: int | str) -> str:
    if i == "*":
        return "*"
    if type(i) is not int or not 1 <= i <= AGENT_MAX:
        raise ValueError(f"agent {i!r} must be an int in 1..{AGENT_MAX} or '*'")
    return str(i)


def prefix(fleet_name: str) -> str:
    """Key prefix of one fleet: ``circumnav/<fleet_name>``."""
    return f"circumnav/{_chunk('fleet name', fleet_name)}"


def row_key(p: str, i: int | str) -> str:
    """Storage key of agent ``i``'s row (``i="*"`` for every row)."""
    return f"{p}/cloud/row/{_agent_chunk(i)}"


def row_selector(p: str, i: int | str, reader: int | None = None) -> str:
    """Selector for a get on row ``i``, telling the cloud's access log who reads."""
    key = row_key(p, i)
    return key if reader is None else f"{key}?{READER_PARAM}={_agent_chunk(reader)}"


def write_key(p: str, i: int | str) -> str:
    """Key of agent ``i``'s acknowledged write (a get whose payload is the row; ``"*"`` for
    the cloud's queryable)."""
    return f"{p}/cloud/write/{_agent_chunk(i)}"


def request_key(p: str, i: int | str) -> str:
    """Agent ``i``'s access requests to the cloud (``RowRequest``, ``RowUpload``)."""
    return f"{p}/cloud/req/{_agent_chunk(i)}"


def reply_key(p: str, i: int | str) -> str:
    """The cloud's replies to agent ``i`` (``CloudReply``)."""
    return f"{p}/cloud/rep/{_agent_chunk(i)}"


def pose_key(p: str, i: int | str) -> str:
    """Motion-capture pose stream of vehicle ``i``."""
    return f"{p}/mocap/pose/{_agent_chunk(i)}"


def bearing_key(p: str, i: int | str) -> str:
    """Bearing sensor of agent ``i`` (a queryable)."""
    return f"{p}/world/bearing/{_agent_chunk(i)}"


def clock_key(p: str, i: int | str) -> str:
    """The world's clock, as read by agent ``i`` (a queryable)."""
    return f"{p}/world/clock/{_agent_chunk(i)}"


def fast_pose_key(p: str, i: int | str) -> str:
    """Where agent ``i`` takes its poses as datagrams (``FastAddress``; ``fastpath``)."""
    return f"{p}/fast/pose/{_agent_chunk(i)}"


def fast_cmd_key(p: str, radio: str) -> str:
    """Where radio ``radio`` takes its agents' commands as datagrams (``FastAddress``)."""
    r = "*" if radio == "*" else _chunk("radio", radio)
    return f"{p}/fast/cmd/{r}"


def fast_cloud_key(p: str) -> str:
    """Where the cloud takes the access channel as datagrams (``FastAddress``; ``fastpath``)."""
    return f"{p}/fast/cloud"


def cmd_key(p: str, i: int | str) -> str:
    """Velocity commands from agent ``i`` to its radio bridge."""
    return f"{p}/radio/cmd/{_agent_chunk(i)}"


def status_key(p: str, i: int | str) -> str:
    """Vehicle status from the radio bridge of vehicle ``i``."""
    return f"{p}/radio/status/{_agent_chunk(i)}"


def telemetry_key(p: str, i: int | str) -> str:
    """Telemetry of agent ``i``."""
    return f"{p}/agent/telemetry/{_agent_chunk(i)}"


def event_key(p: str, i: int | str) -> str:
    """Events of agent ``i``."""
    return f"{p}/agent/event/{_agent_chunk(i)}"


def alive_key(p: str, role: str, name: str) -> str:
    """Liveliness token of process ``name`` of kind ``role`` (``"*"`` allowed in both)."""
    r = "*" if role == "*" else _chunk("role", role)
    n = "*" if name == "*" else _chunk("name", name)
    return f"{p}/alive/{r}/{n}"


def metrics_key(p: str, role: str, name: str) -> str:
    """Metrics stream of process ``name`` of kind ``role``."""
    return f"{p}/metrics/{_chunk('role', role)}/{_chunk('name', name)}"


def agent_of_key(key: str, pattern: str) -> int:
    """Agent index of a concrete ``key`` matching ``pattern`` = ``<base>/*``.

    Example: ``agent_of_key("circumnav/f/cloud/row/3", row_key(p, "*")) == 3``.

    Raises:
        WireError("bad_key"): ``key`` is not ``<base>/`` followed by a decimal index.
        WireError("bad_agent"): the index is outside 1..AGENT_MAX.
    """
    if not pattern.endswith("/*"):
        raise ValueError(f"pattern {pattern!r} must end with '/*'")
    head, _, tail = key.rpartition("/")
    leading_zero = len(tail) > 1 and tail[0] == "0"
    if head != pattern[:-2] or not tail.isascii() or not tail.isdigit() or leading_zero:
        raise WireError("bad_key", f"{key!r} is not {pattern[:-2]}/<agent>")
    if len(tail) > len(str(AGENT_MAX)):
        raise WireError("bad_agent", f"{key!r}: agent index out of 1..{AGENT_MAX}")
    return _agent("agent", int(tail))
