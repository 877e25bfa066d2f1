"""Unit tests of deploy.base.wire: round trips, every rejection reason, fuzzed junk, key space."""

from __future__ import annotations

import math
from typing import Any

import msgpack
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agent.core.row import CloudRow
from deploy.base import wire
from deploy.base.wire import WireError

SAMPLES: list[Any] = [
    CloudRow(3, 12.5, (0.6, -0.8), 0.45, 13.25),
    wire.NoRow(2),
    wire.WriteAck(3, 12.5, True, "stored"),
    wire.ErrorReply("undecodable", "unpack failed"),
    wire.Pose(1, 100.01, 1.5, -2.25, 0.5, 42),
    wire.BearingRequest(4, 7.0),
    wire.Bearing(4, 7.0, math.cos(1.0), math.sin(1.0)),
    wire.VelocityCommand(5, 3.0, 0.1, -0.2, 0.0, 9, 2.99),
    wire.VehicleStatus(5, 3.0, True, "OFFBOARD", True, 300, 2, 3, "holding", 0.0),
    wire.AgentTelemetry(2, 4.0, 0.1, -0.1, 1.25, 0.8, 4.5, 4.1, 10, 40),
    wire.AgentEvent(2, 4.0, "access", "neighbour 3"),
    wire.RowRequest(7, 3),
    wire.RowUpload(8, CloudRow(2, 12.5, (0.6, -0.8), 0.45, 13.25)),
    wire.CloudReply(7, CloudRow(3, 12.5, (0.6, -0.8), 0.45, 13.25)),
    wire.CloudReply(8, wire.WriteAck(2, 12.5, True, "stored")),
    wire.CloudReply(9, wire.NoRow(3)),
    wire.CloudReply(10, wire.ErrorReply("forbidden", "agent 2 reads only row 3")),
    # keep new types here: the tests index the ones above
    wire.RingState(4, (1, 2, 4, 5)),
    wire.CloudReply(11, wire.NoRow(4), wire.RingState(4, (1, 2, 4, 5))),
    wire.ClockReading(12.345),
    wire.Metrics("cloud", "main", 1.7e9, {"acks": 3, "commit_ms_max": 1.5, "ok": True, "s": "x"}),
]


def test_samples_cover_every_message_type() -> None:
    assert {type(m) for m in SAMPLES} == set(wire.MESSAGE_TYPES)


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(msg: Any) -> None:
    data = wire.encode(msg)
    assert len(data) <= wire.MAX_PAYLOAD
    assert wire.decode(data) == msg
    assert wire.decode(data, type(msg)) == msg
    assert msgpack.unpackb(data)["v"] == wire.SCHEMA_VERSION
    assert msgpack.unpackb(data)["k"] == wire.kind_of(type(msg))


def test_row_layout_on_the_wire() -> None:
    assert msgpack.unpackb(wire.encode(SAMPLES[0])) == {
        "v": 3,
        "k": "row",
        "agent": 3,
        "tau": 12.5,
        "phi_hat": [0.6, -0.8],
        "omega": 0.45,
        "tau_next": 13.25,
        "ring": 0,
    }


def test_decoded_row_is_a_core_row_with_tuple_bearing() -> None:
    row = wire.decode(wire.encode(SAMPLES[0]), CloudRow)
    assert type(row) is CloudRow
    assert type(row.phi_hat) is tuple
    assert all(type(v) is float for v in (row.tau, *row.phi_hat, row.omega, row.tau_next))


def test_integer_where_a_float_is_expected_becomes_float() -> None:
    row = wire.decode(_raw(tau=12, tau_next=13), CloudRow)
    assert row.tau == 12.0
    assert type(row.tau) is float


def test_decoded_metrics_values_are_read_only() -> None:
    metrics = wire.decode(wire.encode(SAMPLES[-1]), wire.Metrics)
    with pytest.raises(TypeError):
        metrics.values["acks"] = 4  # type: ignore[index]


@given(
    agent=st.integers(1, wire.AGENT_MAX),
    tau=st.floats(allow_nan=False, allow_infinity=False),
    angle=st.floats(-10.0, 10.0),
    omega=st.floats(allow_nan=False, allow_infinity=False),
    tau_next=st.floats(allow_nan=False, allow_infinity=False),
)
def test_row_round_trip_is_exact(
    agent: int, tau: float, angle: float, omega: float, tau_next: float
) -> None:
    row = CloudRow(agent, tau, (math.cos(angle), math.sin(angle)), omega, tau_next)
    assert wire.decode(wire.encode(row), CloudRow) == row


# --------------------------------------------------------------------------- rejections

_ROW_MAP: dict[str, Any] = msgpack.unpackb(wire.encode(SAMPLES[0]))
_DROP = object()


def _raw(base: dict[str, Any] | None = None, **changes: Any) -> bytes:
    """A row map (or ``base``) with fields changed or, for ``_DROP``, removed."""
    obj = dict(_ROW_MAP if base is None else base)
    for key, value in changes.items():
        if value is _DROP:
            del obj[key]
        else:
            obj[key] = value
    return msgpack.packb(obj, use_bin_type=True)


def _kind_map(msg: Any, **changes: Any) -> bytes:
    return _raw(msgpack.unpackb(wire.encode(msg)), **changes)


_VALID_ROW = wire.encode(SAMPLES[0])
_BIG = 2**64 - 1

REJECTIONS: list[tuple[str, bytes, type | None, str]] = [
    ("reserved byte", b"\xc1", None, "undecodable"),
    ("empty", b"", None, "undecodable"),
    ("truncated", _VALID_ROW[:-3], None, "undecodable"),
    ("trailing bytes", _VALID_ROW + b"\x00", None, "undecodable"),
    ("bad utf-8", b"\x81\xa1v\xa2\xff\xfe", None, "undecodable"),
    ("extension type", msgpack.packb(msgpack.ExtType(5, b"a")), None, "undecodable"),
    ("integer map key", msgpack.packb({1: 2}), None, "undecodable"),
    ("oversize payload", b"\x00" * (wire.MAX_PAYLOAD + 1), None, "too_large"),
    ("long string", _kind_map(SAMPLES[3], detail="x" * 257), None, "too_large"),
    (
        "too many metrics",
        _kind_map(SAMPLES[-1], values={f"m{i}": i for i in range(65)}),
        None,
        "too_large",
    ),
    ("list", msgpack.packb([1, 2]), None, "not_a_map"),
    ("integer", msgpack.packb(5), None, "not_a_map"),
    ("nil", msgpack.packb(None), None, "not_a_map"),
    ("next version", _raw(v=wire.SCHEMA_VERSION + 1), None, "schema_version"),
    ("previous version", _raw(v=wire.SCHEMA_VERSION - 1), None, "schema_version"),
    ("version 0", _raw(v=0), None, "schema_version"),
    ("version missing", _raw(v=_DROP), None, "schema_version"),
    ("version as text", _raw(v=str(wire.SCHEMA_VERSION)), None, "schema_version"),
    ("version as bool", _raw(v=True), None, "schema_version"),
    ("unknown kind", _raw(k="teleport"), None, "unknown_kind"),
    ("kind missing", _raw(k=_DROP), None, "unknown_kind"),
    ("kind not text", _raw(k=1), None, "unknown_kind"),
    ("pose where a row is expected", wire.encode(SAMPLES[4]), CloudRow, "wrong_kind"),
    (
        "upload carrying a pose",
        _kind_map(SAMPLES[12], row=msgpack.unpackb(wire.encode(SAMPLES[4]))),
        None,
        "wrong_kind",
    ),
    ("request for agent 0", _kind_map(SAMPLES[11], agent=0), None, "bad_agent"),
    ("row where an ack is expected", _VALID_ROW, wire.WriteAck, "wrong_kind"),
    ("omega missing", _raw(omega=_DROP), None, "missing_field"),
    ("tau missing", _raw(tau=_DROP), CloudRow, "missing_field"),
    ("extra field", _raw(extra=1), None, "unknown_field"),
    ("tau as text", _raw(tau="12.5"), None, "wrong_type"),
    ("tau nil", _raw(tau=None), None, "wrong_type"),
    ("tau as bool", _raw(tau=True), None, "wrong_type"),
    ("phi_hat scalar", _raw(phi_hat=1.0), None, "wrong_type"),
    ("phi_hat of 1", _raw(phi_hat=[1.0]), None, "wrong_type"),
    ("phi_hat of 3", _raw(phi_hat=[1.0, 0.0, 0.0]), None, "wrong_type"),
    ("phi_hat as map", _raw(phi_hat={"x": 1.0}), None, "wrong_type"),
    ("accepted as int", _kind_map(SAMPLES[2], accepted=1), None, "wrong_type"),
    ("seq as float", _kind_map(SAMPLES[4], seq=1.0), None, "wrong_type"),
    ("mode as int", _kind_map(SAMPLES[8], mode=5), None, "wrong_type"),
    ("unknown stream state", _kind_map(SAMPLES[8], stream="flying"), None, "out_of_range"),
    ("metric value a map", _kind_map(SAMPLES[-1], values={"a": {}}), None, "wrong_type"),
    ("metrics not a map", _kind_map(SAMPLES[-1], values=[1]), None, "wrong_type"),
    ("tau NaN", _raw(tau=math.nan), None, "non_finite"),
    ("tau +inf", _raw(tau=math.inf), None, "non_finite"),
    ("tau_next -inf", _raw(tau_next=-math.inf), None, "non_finite"),
    ("omega NaN", _raw(omega=math.nan), None, "non_finite"),
    ("phi_hat NaN", _raw(phi_hat=[math.nan, 1.0]), None, "non_finite"),
    ("pose x inf", _kind_map(SAMPLES[4], x=math.inf), None, "non_finite"),
    ("metric NaN", _kind_map(SAMPLES[-1], values={"a": math.nan}), None, "non_finite"),
    ("clock NaN", _kind_map(SAMPLES[-2], t=math.nan), None, "non_finite"),
    ("seq negative", _kind_map(SAMPLES[4], seq=-1), None, "out_of_range"),
    ("seq beyond 2**63", _kind_map(SAMPLES[4], seq=_BIG), None, "out_of_range"),
    ("metric beyond 2**63", _kind_map(SAMPLES[-1], values={"a": _BIG}), None, "out_of_range"),
    ("unknown event kind", _kind_map(SAMPLES[10], kind="party"), None, "out_of_range"),
    ("agent 0", _raw(agent=0), None, "bad_agent"),
    ("agent negative", _raw(agent=-3), None, "bad_agent"),
    ("agent too big", _raw(agent=wire.AGENT_MAX + 1), None, "bad_agent"),
    ("agent as bool", _raw(agent=True), None, "bad_agent"),
    ("agent as float", _raw(agent=3.0), None, "bad_agent"),
    ("agent as text", _raw(agent="3"), None, "bad_agent"),
    ("no_row agent 0", _kind_map(SAMPLES[1], agent=0), None, "bad_agent"),
    ("phi_hat too long", _raw(phi_hat=[1.0, 0.1]), None, "not_unit"),
    ("phi_hat zero", _raw(phi_hat=[0.0, 0.0]), None, "not_unit"),
    ("phi_hat off by 2e-6", _raw(phi_hat=[1.0 + 2e-6, 0.0]), None, "not_unit"),
    ("bearing not unit", _kind_map(SAMPLES[6], phi_x=0.5, phi_y=0.5), None, "not_unit"),
]


@pytest.mark.parametrize(("name", "data", "expected", "reason"), REJECTIONS, ids=lambda x: x)
def test_rejection(name: str, data: bytes, expected: type | None, reason: str) -> None:
    with pytest.raises(WireError) as info:
        wire.decode(data, expected)
    assert info.value.reason == reason, info.value


def test_every_reason_except_bad_key_is_exercised_by_decode() -> None:
    assert {r for *_, r in REJECTIONS} == wire.REASONS - {"bad_key"}


def test_unit_tolerance_accepts_round_off() -> None:
    row = wire.decode(_raw(phi_hat=[1.0 + 5e-7, 0.0]), CloudRow)
    assert row.phi_hat == (1.0 + 5e-7, 0.0)


@pytest.mark.parametrize(
    ("msg", "reason"),
    [
        (CloudRow(3, math.nan, (1.0, 0.0), 0.1, 1.0), "non_finite"),
        (CloudRow(3, 1.0, (1.0, 1.0), 0.1, 1.0), "not_unit"),
        (CloudRow(0, 1.0, (1.0, 0.0), 0.1, 1.0), "bad_agent"),
        (wire.Bearing(1, 0.0, 0.0, 0.0), "not_unit"),
        (wire.Pose(1, 0.0, 0.0, 0.0, 0.0, -1), "out_of_range"),
        (wire.AgentEvent(1, 0.0, "x" * 300, ""), "too_large"),
        (wire.Metrics("cloud", "main", 0.0, {f"k{i}": "v" * 200 for i in range(30)}), "too_large"),
    ],
    ids=lambda x: type(x).__name__ if not isinstance(x, str) else x,
)
def test_encode_refuses_invalid_messages(msg: Any, reason: str) -> None:
    with pytest.raises(WireError) as info:
        wire.encode(msg)
    assert info.value.reason == reason


def test_encode_refuses_non_messages() -> None:
    with pytest.raises(TypeError):
        wire.encode((1, 2))  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        wire.decode(_VALID_ROW, dict)


def test_wire_error_reason_must_be_known() -> None:
    with pytest.raises(ValueError):
        WireError("bogus")
    err = WireError("too_large", "12 kB")
    assert (err.reason, err.detail, str(err)) == ("too_large", "12 kB", "too_large: 12 kB")


# --------------------------------------------------------------------------- fuzzing


def _assert_wire_error_or_valid(data: bytes) -> None:
    try:
        msg = wire.decode(data)
    except WireError as exc:
        assert exc.reason in wire.REASONS
    else:
        assert wire.decode(wire.encode(msg)) == msg


@given(st.binary(max_size=wire.MAX_PAYLOAD + 16))
def test_random_bytes_raise_only_wire_error(data: bytes) -> None:
    _assert_wire_error_or_valid(data)


_scalars = (
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats()
    | st.text(max_size=20)
    | st.binary(max_size=20)
)
_values = st.recursive(
    _scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner),
    max_leaves=12,
)


@given(_values)
def test_random_msgpack_values_raise_only_wire_error(value: Any) -> None:
    _assert_wire_error_or_valid(msgpack.packb(value, use_bin_type=True))


@given(st.sampled_from(SAMPLES), st.data())
def test_one_mutated_field_is_rejected_or_valid(msg: Any, data: st.DataObject) -> None:
    obj = msgpack.unpackb(wire.encode(msg))
    key = data.draw(st.sampled_from(sorted(obj)))
    obj[key] = data.draw(_values)
    _assert_wire_error_or_valid(msgpack.packb(obj, use_bin_type=True))


# --------------------------------------------------------------------------- key space


def test_keys() -> None:
    p = wire.prefix("lab-1")
    assert p == "circumnav/lab-1"
    assert wire.row_key(p, 3) == "circumnav/lab-1/cloud/row/3"
    assert wire.row_key(p, "*") == "circumnav/lab-1/cloud/row/*"
    assert wire.row_selector(p, 4, reader=3) == "circumnav/lab-1/cloud/row/4?reader=3"
    assert wire.row_selector(p, 4) == "circumnav/lab-1/cloud/row/4"
    assert wire.request_key(p, 3) == "circumnav/lab-1/cloud/req/3"
    assert wire.reply_key(p, 3) == "circumnav/lab-1/cloud/rep/3"
    assert wire.clock_key(p, 2) == "circumnav/lab-1/world/clock/2"
    assert wire.pose_key(p, 2) == "circumnav/lab-1/mocap/pose/2"
    assert wire.bearing_key(p, 2) == "circumnav/lab-1/world/bearing/2"
    assert wire.cmd_key(p, 2) == "circumnav/lab-1/radio/cmd/2"
    assert wire.status_key(p, 2) == "circumnav/lab-1/radio/status/2"
    assert wire.telemetry_key(p, 2) == "circumnav/lab-1/agent/telemetry/2"
    assert wire.event_key(p, 2) == "circumnav/lab-1/agent/event/2"
    assert wire.alive_key(p, "cloud", "main") == "circumnav/lab-1/alive/cloud/main"
    assert wire.alive_key(p, "*", "*") == "circumnav/lab-1/alive/*/*"
    assert wire.metrics_key(p, "agent", "3") == "circumnav/lab-1/metrics/agent/3"


@pytest.mark.parametrize("name", ["", "a/b", "*", "a b", "**", "x$", "ä"])
def test_bad_fleet_names_are_refused(name: str) -> None:
    with pytest.raises(ValueError):
        wire.prefix(name)


@pytest.mark.parametrize("agent", [0, -1, wire.AGENT_MAX + 1, True, 1.0, "3", "**"])
def test_bad_agent_in_key_builders_is_refused(agent: Any) -> None:
    with pytest.raises(ValueError):
        wire.row_key("circumnav/f", agent)


@pytest.mark.parametrize(
    ("key", "result"),
    [
        ("circumnav/f/cloud/row/1", 1),
        ("circumnav/f/cloud/row/9999", 9999),
        ("circumnav/f/cloud/row/*", "bad_key"),
        ("circumnav/f/cloud/row/01", "bad_key"),
        ("circumnav/f/cloud/row/", "bad_key"),
        ("circumnav/f/cloud/row/3/x", "bad_key"),
        ("circumnav/g/cloud/row/3", "bad_key"),
        ("circumnav/f/cloud/rep/3", "bad_key"),
        ("circumnav/f/cloud/row/-3", "bad_key"),
        ("circumnav/f/cloud/row/٣", "bad_key"),
        ("circumnav/f/cloud/row/0", "bad_agent"),
        ("circumnav/f/cloud/row/10000", "bad_agent"),
        ("circumnav/f/cloud/row/" + "9" * 5000, "bad_agent"),
    ],
)
def test_agent_of_key(key: str, result: int | str) -> None:
    pattern = wire.row_key("circumnav/f", "*")
    if isinstance(result, int):
        assert wire.agent_of_key(key, pattern) == result
    else:
        with pytest.raises(WireError) as info:
            wire.agent_of_key(key, pattern)
        assert info.value.reason == result


def test_wire_imports_no_transport() -> None:
    import subprocess
    import sys

    code = "import sys, deploy.base.wire; print(sorted({'zenoh', 'socket'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# --------------------------------------------------------------------------- the access channel


def test_access_channel_keys() -> None:
    p = wire.prefix("f")
    assert wire.request_key(p, 3) == "circumnav/f/cloud/req/3"
    assert wire.reply_key(p, "*") == "circumnav/f/cloud/rep/*"
    assert wire.agent_of_key(wire.request_key(p, 12), wire.request_key(p, "*")) == 12


def test_nested_row_is_checked_like_a_row() -> None:
    """A row inside an upload gets every check a row gets: non-finite numbers, a bearing
    that is not a unit vector and unknown fields are refused with the row's reasons."""
    good = msgpack.unpackb(wire.encode(wire.RowUpload(1, SAMPLES[0])))
    for field, value, reason in [
        ("omega", float("nan"), "non_finite"),
        ("phi_hat", [1.0, 1.0], "not_unit"),
        ("extra", 1, "unknown_field"),
        ("v", 1, "schema_version"),
    ]:
        bad = {**good, "row": {**good["row"], field: value}}
        with pytest.raises(WireError) as info:
            wire.decode(msgpack.packb(bad), wire.RowUpload)
        assert info.value.reason == reason, field


def test_nested_message_of_the_wrong_kind_is_refused() -> None:
    inner = msgpack.unpackb(wire.encode(wire.Pose(1, 1.0, 0.0, 0.0, 0.0, 1)))
    for outer in (
        {"v": wire.SCHEMA_VERSION, "k": "row_upload", "req": 1, "row": inner},
        {"v": wire.SCHEMA_VERSION, "k": "cloud_reply", "req": 1, "body": inner},
    ):
        with pytest.raises(WireError) as info:
            wire.decode(msgpack.packb(outer))
        assert info.value.reason == "wrong_kind"
    with pytest.raises(WireError) as info:
        wire.decode(
            msgpack.packb({"v": wire.SCHEMA_VERSION, "k": "cloud_reply", "req": 1, "body": [1, 2]})
        )
    assert info.value.reason == "wrong_type"


def test_decode_builds_each_message_in_its_class_field_order() -> None:
    import dataclasses

    # decode constructs messages positionally: the schema's field order is the class's
    for msg in SAMPLES:
        names = [f.name for f in dataclasses.fields(type(msg))]
        assert list(msgpack.unpackb(wire.encode(msg)))[2:] == names


@pytest.mark.parametrize("req", [0, 1, 127, 128, 2**16, 2**32, 2**63 - 1])
@pytest.mark.parametrize(
    "body", [SAMPLES[0], wire.NoRow(2), SAMPLES[2], SAMPLES[3]], ids=lambda m: type(m).__name__
)
def test_a_spliced_cloud_reply_is_the_encoded_reply_byte_for_byte(req: int, body: Any) -> None:
    assert wire.encode_cloud_reply(req, wire.encode(body)) == wire.encode(
        wire.CloudReply(req, body)
    )


def test_a_spliced_cloud_reply_refuses_a_bad_request_number() -> None:
    with pytest.raises(WireError) as err:
        wire.encode_cloud_reply(-1, wire.encode(wire.NoRow(2)))
    assert err.value.reason == "out_of_range"


def test_every_event_kind_the_agent_sends_is_in_the_schema() -> None:
    """An event the schema refuses is lost at encode time: every literal kind the agent's shell
    and process emit must be one of EVENT_KINDS."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "agent"
    kinds = {
        m.group(1)
        for path in root.glob("*.py")
        for m in re.finditer(r"_event\(\s*\w+,\s*\"(\w+)\"", path.read_text(encoding="utf-8"))
    }
    assert kinds, "no event literals found: the pattern no longer matches the shell's calls"
    assert kinds <= wire.EVENT_KINDS, sorted(kinds - wire.EVENT_KINDS)
