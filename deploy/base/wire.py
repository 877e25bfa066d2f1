"""The one wire schema of circumnav: every byte that crosses a process boundary.

It owns the Zenoh key expressions (as functions; the key space is tabled in the README, "Key
space"), the message types (defined in :mod:`deploy.base.messages`, re-exported here), their
msgpack encoding, the schema version and the single :class:`WireError`; no zenoh or socket.

A message is a msgpack map ``{"v": SCHEMA_VERSION, "k": kind, <field>: <value>, ...}`` with
exactly the fields of its dataclass, in their order; floats are float64.  Decoding is strict
(unknown or missing fields, wrong types, non-finite floats, out-of-range integers, bearings
that are not unit vectors, payloads over :data:`MAX_PAYLOAD` raise :class:`WireError` with a
reason from :data:`REASONS`), so the core trusts what :func:`decode` returns.  :func:`encode`
applies the same checks: a :class:`WireError` from it is a bug in the caller.  On the access
channel agent i may read rows i and i mod N + 1 and write row i.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from types import MappingProxyType
from typing import Any, Final, TypeAlias

import msgpack

from agent.core.membership import Ring
from agent.core.row import CloudRow

# the messages (deploy/base/messages.py), re-exported: every process uses them as wire.<Name>
from deploy.base.messages import EVENT_KINDS as EVENT_KINDS
from deploy.base.messages import STREAM_STATES as STREAM_STATES
from deploy.base.messages import AgentEvent as AgentEvent
from deploy.base.messages import AgentTelemetry as AgentTelemetry
from deploy.base.messages import Bearing as Bearing
from deploy.base.messages import BearingRequest as BearingRequest
from deploy.base.messages import ClockReading as ClockReading
from deploy.base.messages import CloudReply as CloudReply
from deploy.base.messages import ErrorReply as ErrorReply
from deploy.base.messages import Message as Message
from deploy.base.messages import Metrics as Metrics
from deploy.base.messages import MetricValue as MetricValue
from deploy.base.messages import NoRow as NoRow
from deploy.base.messages import Pose as Pose
from deploy.base.messages import RingState as RingState
from deploy.base.messages import RowRequest as RowRequest
from deploy.base.messages import RowUpload as RowUpload
from deploy.base.messages import VehicleStatus as VehicleStatus
from deploy.base.messages import VelocityCommand as VelocityCommand
from deploy.base.messages import WriteAck as WriteAck
from deploy.base.messages import status_says as status_says

SCHEMA_VERSION: Final = 3
MAX_PAYLOAD: Final = 4096  # largest accepted encoded message [bytes]
AGENT_MAX: Final = 9999  # largest agent index; a fleet of N agents uses 1..N
UNIT_TOL: Final = 1e-6  # tolerance on | |phi| - 1 | for bearing vectors
STR_MAX: Final = 256  # longest text field [characters]
METRICS_MAX: Final = 64  # most entries in one Metrics.values
INT_MAX: Final = 2**63 - 1
READER_PARAM: Final = "reader"  # selector parameter naming who reads a row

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
    """Bytes or a key that do not follow this schema: ``reason`` (from :data:`REASONS`, a
    counter name) and ``detail`` (names the offending field)."""

    def __init__(self, reason: str, detail: str = "") -> None:
        if reason not in REASONS:
            raise ValueError(f"unknown WireError reason {reason!r}")
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


# --------------------------------------------------------------------------- field checks
# A check takes (field name, value) and returns the normalised value or raises WireError.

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


def _one_of(values: frozenset[str]) -> _Check:
    def check(name: str, v: Any) -> str:
        s = _str(name, v)
        if s not in values:
            raise WireError("out_of_range", f"{name}={s!r} is not one of {sorted(values)}")
        return s

    return check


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


def _nested(*classes: type, optional: bool = False) -> _Check:
    """Check of a field holding a message of one of ``classes`` (or None if ``optional``): an
    instance when encoding, its map (with its own ``"v"`` and ``"k"``) when decoding."""

    def check(name: str, v: Any) -> Any:
        if isinstance(v, classes) or (optional and v is None):
            return v
        if type(v) is not dict:
            raise WireError("wrong_type", f"{name} must be a message map")
        msg = _from_obj(v)
        if not isinstance(msg, classes):
            kinds = ", ".join(repr(_BY_CLASS[c].kind) for c in classes)
            raise WireError("wrong_kind", f"{name} is {v.get('k')!r}, expected one of {kinds}")
        return msg

    return check


def _members(name: str, v: Any) -> tuple[int, ...]:
    if type(v) not in (list, tuple):
        raise WireError("wrong_type", f"{name} must be a list of agent indices")
    out = tuple(_agent(f"{name}[{k}]", a) for k, a in enumerate(v))
    if any(a >= b for a, b in itertools.pairwise(out)):
        raise WireError("out_of_range", f"{name}={list(out)} is not strictly increasing")
    return out


def _check_whole(msg: Any) -> None:
    """The checks that span several fields of a message, encoded or decoded: a bearing's
    (phi_x, phi_y) is a unit vector."""
    if type(msg) is Bearing:
        _unit("phi", msg.phi_x, msg.phi_y)


@dataclass(frozen=True, slots=True)
class _Schema:
    kind: str
    cls: type
    fields: tuple[tuple[str, _Check], ...]


def _schema(kind: str, cls: type, checks: tuple[_Check, ...]) -> _Schema:
    """The schema of ``cls``: one check per dataclass field, in field order."""
    names = [f.name for f in fields(cls)]
    return _Schema(kind, cls, tuple(zip(names, checks, strict=True)))


_stream_state = _one_of(STREAM_STATES)
_SCHEMAS: Final = (
    _schema("row", CloudRow, (_agent, _float, _unit2, _float, _float, _count)),
    _schema("no_row", NoRow, (_agent,)),
    _schema("write_ack", WriteAck, (_agent, _float, _bool, _str)),
    _schema("error", ErrorReply, (_str, _str)),
    _schema("row_request", RowRequest, (_count, _agent)),
    _schema("row_upload", RowUpload, (_count, _nested(CloudRow))),
    _schema(
        "cloud_reply",
        CloudReply,
        (_count, _nested(CloudRow, NoRow, WriteAck, ErrorReply), _nested(RingState, optional=True)),
    ),
    _schema("ring", RingState, (_count, _members)),
    _schema("pose", Pose, (_agent, _float, _float, _float, _float, _count)),
    _schema("bearing_request", BearingRequest, (_agent, _float)),
    _schema("bearing", Bearing, (_agent, _float, _float, _float)),
    _schema("clock", ClockReading, (_float,)),
    _schema(
        "velocity_command",
        VelocityCommand,
        (_agent, _float, _float, _float, _float, _count, _float),
    ),
    _schema(
        "vehicle_status",
        VehicleStatus,
        (_agent, _float, _bool, _str, _bool, _count, _count, _count, _stream_state, _float),
    ),
    _schema(
        "agent_telemetry",
        AgentTelemetry,
        (_agent, _float, _float, _float, _float, _float, _float, _float, _count, _count),
    ),
    _schema("agent_event", AgentEvent, (_agent, _float, _one_of(EVENT_KINDS), _str)),
    _schema("metrics", Metrics, (_str, _str, _float, _metric_values)),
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
        if t in _SCALARS or value is None:
            pass
        elif t in _BY_CLASS:  # a nested message (_nested)
            value = _to_obj(value)
        elif isinstance(value, Mapping):
            value = dict(value)
        out[name] = value
    _check_whole(msg)
    return out


def encode(msg: Message) -> bytes:
    """Encode ``msg`` as one msgpack map; raises :class:`WireError` if ``msg`` is invalid."""
    data: bytes = msgpack.packb(_to_obj(msg), use_bin_type=True)
    if len(data) > MAX_PAYLOAD:
        raise WireError("too_large", f"{_BY_CLASS[type(msg)].kind} encodes to {len(data)} bytes")
    return data


_REPLY_HEAD: Final = b"\x85" + b"".join(
    msgpack.packb(x) for x in ("v", SCHEMA_VERSION, "k", "cloud_reply", "req")
)
_REPLY_BODY: Final = msgpack.packb("body")
_REPLY_RING: Final = msgpack.packb("ring")
_NIL: Final = msgpack.packb(None)


def encode_cloud_reply(req: int, body: bytes, ring: bytes | None = None) -> bytes:
    """``encode(CloudReply(req, b, r))`` given ``body = encode(b)`` and ``ring = encode(r)``
    (None: ``r`` is None), byte for byte: the cloud keeps each stored row and its ring encoded
    once and splices them into every reply that serves them."""
    parts = (_REPLY_HEAD, msgpack.packb(_count("req", req)), _REPLY_BODY, body, _REPLY_RING)
    return b"".join((*parts, _NIL if ring is None else ring))


def ring_state(ring: Ring) -> RingState:
    return RingState(ring.version, ring.members)


def ring_of(msg: RingState) -> Ring:
    """The core's :class:`Ring` of a decoded ``RingState`` (valid: checked by :func:`decode`)."""
    return Ring(msg.version, msg.members)


def decode(data: bytes | bytearray | memoryview, expected: type | None = None) -> Any:
    """Decode and validate one message (of class ``expected``, if given); raises
    :class:`WireError` when the bytes do not follow the schema."""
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
    if len(obj) != len(schema.fields) + 2 or not obj.keys() <= _KEYS[schema.kind]:
        extra = sorted(str(k) for k in obj.keys() - _KEYS[schema.kind])
        if extra:
            raise WireError("unknown_field", f"{kind}: {', '.join(extra)}")
    values = []
    for name, check in schema.fields:
        if name not in obj:
            raise WireError("missing_field", f"{kind}.{name}")
        values.append(check(name, obj[name]))
    msg = schema.cls(*values)
    _check_whole(msg)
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


def _per_agent(path: str, doc: str) -> Callable[[str, int | str], str]:
    """The key function ``f(p, i)`` = ``{p}/{path}/{i}`` (``i = "*"``: every agent)."""

    def key(p: str, i: int | str) -> str:
        return f"{p}/{path}/{_agent_chunk(i)}"

    key.__doc__ = doc
    return key


row_key: Final = _per_agent("cloud/row", "Agent i's row in the cloud (a queryable).")
request_key: Final = _per_agent("cloud/req", "Agent i's requests to the cloud.")
reply_key: Final = _per_agent("cloud/rep", "The cloud's replies to agent i.")
pose_key: Final = _per_agent("mocap/pose", "Motion-capture pose stream of vehicle i.")
bearing_key: Final = _per_agent("world/bearing", "Bearing sensor of agent i (a queryable).")
clock_key: Final = _per_agent("world/clock", "The world's clock as read by agent i (a queryable).")
cmd_key: Final = _per_agent("radio/cmd", "Velocity commands of agent i to its radio bridge.")
status_key: Final = _per_agent("radio/status", "Status of vehicle i from its radio bridge.")
telemetry_key: Final = _per_agent("agent/telemetry", "Telemetry of agent i.")
event_key: Final = _per_agent("agent/event", "Events of agent i.")


def ring_key(p: str) -> str:
    """The ring's membership (``RingState``): the cloud puts it and answers gets on it."""
    return f"{p}/ring"


def row_selector(p: str, i: int | str, reader: int | None = None) -> str:
    """Selector for a get on row ``i``, telling the cloud's access log who reads."""
    key = row_key(p, i)
    return key if reader is None else f"{key}?{READER_PARAM}={_agent_chunk(reader)}"


def alive_key(p: str, role: str, name: str) -> str:
    """Liveliness token of process ``name`` of kind ``role`` (``"*"`` allowed in both)."""
    r = "*" if role == "*" else _chunk("role", role)
    n = "*" if name == "*" else _chunk("name", name)
    return f"{p}/alive/{r}/{n}"


def metrics_key(p: str, role: str, name: str) -> str:
    """Metrics stream of process ``name`` of kind ``role``."""
    return f"{p}/metrics/{_chunk('role', role)}/{_chunk('name', name)}"


def agent_of_key(key: str, pattern: str) -> int:
    """Agent index of a concrete ``key`` matching ``pattern`` = ``<base>/*``, e.g.
    ``agent_of_key("circumnav/f/cloud/row/3", row_key(p, "*")) == 3``.  Raises
    ``WireError("bad_key")`` unless ``key`` is ``<base>/<decimal>``, ``"bad_agent"`` outside
    1..AGENT_MAX."""
    if not pattern.endswith("/*"):
        raise ValueError(f"pattern {pattern!r} must end with '/*'")
    head, _, tail = key.rpartition("/")
    leading_zero = len(tail) > 1 and tail[0] == "0"
    if head != pattern[:-2] or not tail.isascii() or not tail.isdigit() or leading_zero:
        raise WireError("bad_key", f"{key!r} is not {pattern[:-2]}/<agent>")
    if len(tail) > len(str(AGENT_MAX)):
        raise WireError("bad_agent", f"{key!r}: agent index out of 1..{AGENT_MAX}")
    return _agent("agent", int(tail))
