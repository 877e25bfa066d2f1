"""Scenario 8 (issue 4): bad input on every key the fleet listens on and on every MAVLink port.

One fleet (N = 3 single integrators, Rule B, kappa = 1, alpha = 0.5) runs for the whole module.
A rogue Zenoh client and a rogue UDP socket send it hypothesis-generated junk, one hypothesis
run per class of junk so that every class is exercised: random bytes, msgpack values that are
not maps, maps with a wrong ``"v"`` or ``"k"``, missing, extra or wrongly typed fields, NaN and
infinities, floats beyond MAVLink's float32, integers out of range, agent ids 0, -1, N + 1,
10**9 (and another agent's), payloads up to 3 MB, junk key chunks, replays of old rows,
commands and poses; and random datagrams, truncated or corrupted MAVLink frames, MAVLink 1
frames, unknown message ids and well-formed messages with NaN fields or for another system to
every emulated vehicle and to every socket of the radio bridge.

=============================  =================  ============================================
key / port (p = key prefix)    listener           rejections counted in
=============================  =================  ============================================
get ``{p}/cloud/row/<k>``      cloud queryable    ``rejected.bad_agent``; an error reply
put ``{p}/cloud/req/<k>``      cloud channel      ``rejected.<reason>`` (on the direct link);
                                                  replays: a refusing ``WriteAck``
get ``{p}/world/bearing/<k>``  world queryable    world.json ``bearing_rejected``; the reply
put ``{p}/radio/cmd/<i>``      radio bridge       ``commands.bad_commands`` / ``wrong_agent`` /
                                                  ``dropped_old``
put ``{p}/mocap/pose/<i>``     agent i            ``bad_inputs``, ``shell.stale_poses``
put ``{p}/radio/status/<i>``   agents i and i - 1 ``bad_inputs``
put ``{p}/agent/event/<i>``    the launcher       (its observer keeps counting accesses)
tokens ``{p}/alive/agent/<j>`` agent j - 1        (events only)
UDP ``vehicles.port(i)``       emulated vehicle   world.json vehicle counters
UDP sockets of the bridge      radio bridge       ``bad_data``, ``foreign_messages``
=============================  =================  ============================================

Each item is first judged by a small oracle written from the documented rules (the wire schema,
Table I, the MAVLink shells), and each counter must grow by exactly what was sent (by at least
that much where the legitimate fleet adds to it too). An item the oracle says would be
*accepted* (well-formed, fresh, for the right agent) is never sent: that is spoofing, a matter
for authentication (``zenoh.auth``), not for input validation.

Afterwards every process is alive and exits 0 with no traceback in its log, the agents keep
accessing the cloud, the formation converges, and the cloud holds exactly the rows the agents
last wrote.
"""

from __future__ import annotations

import json
import math
import random
import re
import socket
import sqlite3
import string
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack
import psutil
import pytest
import zenoh
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2

from agent.core.geometry import TWO_PI
from agent.core.row import CloudRow
from deploy.base import wire
from deploy.base.config import DeployConfig
from deploy.base.session import client_config, direct, open_session
from deploy.launch import status
from deploy.launch.up import Fleet
from radio import bridge
from radio.mavlink_codec import Decoder
from tests.integration.conftest import fleet_config
from world.mavlink_vehicle import decode_command, decode_setpoint, parse_datagram
from world.offboard import MavResult

pytestmark = [pytest.mark.integration, pytest.mark.fleet]

N = 3
AGENTS = range(1, N + 1)
RADIO = "radio0"
EXAMPLES = 8  # hypothesis examples per class of junk and boundary
GET_TIMEOUT_S = 5.0
SETTLE_S = 15.0  # deadline for counters and rows to get where they must [s]
AFTER_S = 8.0  # the fleet runs on at least this long after the barrage [s, mission time]
END_S = 20.0  # ... and at least until then (it has converged by ~15 s without junk) [s]
ROGUE_SYSID, ROGUE_COMP = 200, 250  # MAVLink ids of the rogue (no vehicle has them)
REPLAY_REQ = 10**12  # request numbers of replayed uploads (no agent gets that far)
PROBE_COMMAND = 31010  # MAV_CMD_USER_1: an emulated vehicle answers it UNSUPPORTED
F32_MAX = 3.4028234663852886e38


def run_examples(strategy: st.SearchStrategy[Any], send: Callable[[Any], None]) -> None:
    """Feed ``EXAMPLES`` deterministic hypothesis examples of ``strategy`` to ``send``."""

    @settings(
        max_examples=EXAMPLES,
        deadline=None,
        derandomize=True,
        database=None,
        phases=(Phase.explicit, Phase.generate, Phase.shrink),
        suppress_health_check=list(HealthCheck),
        print_blob=False,
    )
    @given(strategy)
    def run(case: Any) -> None:
        send(case)

    run()


# =============================================================================== junk (pure)

INTS = st.integers(-(2**63), 2**64 - 1)  # what msgpack carries
NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
BEYOND_F32 = st.floats(min_value=F32_MAX * 1.01, max_value=1.7e308) | st.floats(
    max_value=-F32_MAX * 1.01, min_value=-1.7e308
)
BAD_AGENTS = [0, -1, N + 1, N + 7, 10**9, 2**63 - 1, -(2**63), 2**64 - 1, True]
NOT_A_NUMBER = st.one_of(
    st.none(),
    st.booleans(),
    st.text(max_size=6),
    st.binary(max_size=6),
    st.lists(st.integers(-3, 3), max_size=3),
    st.dictionaries(st.text(max_size=3), INTS),
)
NOT_A_STRING = st.one_of(st.none(), INTS, st.floats(), st.binary(max_size=4))
NOT_A_BOOL = st.one_of(st.none(), st.integers(0, 1), st.text(max_size=3), st.floats())
NON_MAPS = st.one_of(
    st.none(),
    st.booleans(),
    INTS,
    st.floats(),
    st.text(max_size=20),
    st.binary(max_size=20),
    st.lists(INTS, max_size=5),
)
PAYLOAD_CLASSES = (
    "random",
    "not_a_map",
    "version",
    "kind",
    "missing",
    "extra",
    "type",
    "non_finite",
    "beyond_f32",
    "agent",
    "int_range",
    "oversize",
)
KEY_ALPHABET = string.ascii_letters + string.digits + "_.-"
AGENT_CHUNKS = {str(i) for i in range(1, N + 1)}
JUNK_CHUNKS = (
    st.sampled_from(["0", "-1", str(N + 1), str(10**9), "01", "abc", "1.0", "3-"])
    | st.text(KEY_ALPHABET, min_size=1, max_size=10)
).filter(lambda s: s not in AGENT_CHUNKS)


def template(msg: wire.Message) -> dict[str, Any]:
    """The msgpack map of a valid message, to be corrupted."""
    out: dict[str, Any] = msgpack.unpackb(wire.encode(msg), raw=False)
    return out


def pack(obj: Any) -> bytes:
    return bytes(msgpack.packb(obj, use_bin_type=True))


@st.composite
def corrupted(draw: st.DrawFn, base: dict[str, Any], how: str) -> bytes:
    """The map ``base`` with one violation of kind ``how`` (see ``PAYLOAD_CLASSES``)."""
    d = dict(base)
    fields = [k for k in d if k not in ("v", "k")]
    name = draw(st.sampled_from(fields))
    floats = [k for k in fields if type(d[k]) in (float, list)]
    ints = [k for k in fields if type(d[k]) is int and k != "agent"]
    if how == "version":
        d["v"] = draw(INTS.filter(lambda x: x != 1) | NOT_A_NUMBER | st.just(1.0))
        if draw(st.booleans()):
            del d["v"]
    elif how == "kind":
        kinds = [wire.kind_of(c) for c in wire.MESSAGE_TYPES if wire.kind_of(c) != d["k"]]
        d["k"] = draw(st.sampled_from(kinds) | st.text(max_size=8) | NOT_A_STRING)
    elif how == "missing":
        del d[name]
    elif how == "extra":
        d[draw(st.text(min_size=1, max_size=8).filter(lambda k: k not in d))] = draw(INTS)
    elif how == "type":
        value = d[name]
        if type(value) is bool:
            d[name] = draw(NOT_A_BOOL)
        elif type(value) is str:
            d[name] = draw(NOT_A_STRING)
        elif type(value) is list:
            d[name] = draw(NOT_A_NUMBER | st.lists(st.floats(-1, 1), min_size=3, max_size=4))
        else:
            d[name] = draw(NOT_A_NUMBER)
    elif how in ("non_finite", "beyond_f32"):
        name = draw(st.sampled_from(floats))
        bad = draw(NON_FINITE if how == "non_finite" else BEYOND_F32)
        d[name] = [bad, 0.0] if type(d[name]) is list else bad
    elif how == "agent":
        d["agent"] = draw(st.sampled_from([*BAD_AGENTS, d["agent"] % N + 1]))
    elif how == "int_range" and ints:
        d[draw(st.sampled_from(ints))] = draw(st.sampled_from([-1, -(2**63), 2**64 - 1]))
    return pack(d)


@st.composite
def oversize(draw: st.DrawFn, base: dict[str, Any]) -> bytes:
    """Above ``wire.MAX_PAYLOAD`` (up to 3 MB): random bytes, or a valid map with padding."""
    size = draw(st.integers(wire.MAX_PAYLOAD + 1, 70_000) | st.sampled_from([1 << 20, 3 << 20]))
    if draw(st.booleans()):
        return random.Random(size).randbytes(size)
    return pack({**base, "pad": "x" * size})


def payloads(how: str, base: dict[str, Any]) -> st.SearchStrategy[bytes]:
    if how == "random":
        return st.binary(max_size=600)
    if how == "not_a_map":
        return NON_MAPS.map(pack)
    if how == "oversize":
        return oversize(base)
    return corrupted(base, how)


def per_agent(how: str, make: Callable[[int], wire.Message]) -> st.SearchStrategy[Any]:
    """(agent i, junk of class ``how`` built around ``make(i)``)."""
    return st.integers(1, N).flatmap(
        lambda i: st.tuples(st.just(i), payloads(how, template(make(i))))
    )


# =============================================================================== oracles (pure)


def channel_verdict(chunk: str, payload: bytes, pattern: str) -> str:
    """The cloud's counter for ``payload`` on the access channel ``<pattern base>/<chunk>``:
    the wire schema, then who may read which row, then Table I (the template row is older
    than any the agents have stored)."""
    try:
        asker = wire.agent_of_key(f"{pattern[:-2]}/{chunk}", pattern)
        msg = wire.decode(payload)
    except wire.WireError as exc:
        return exc.reason
    if not isinstance(msg, wire.RowRequest | wire.RowUpload):
        return "wrong_kind"
    if asker > N:
        return "bad_agent"
    if isinstance(msg, wire.RowRequest):
        return "accepted" if msg.agent in (asker, asker % N + 1) else "forbidden"
    if msg.row.agent != asker:
        return "key_mismatch"
    return "stale" if msg.row.tau < 0 else "accepted"


def bearing_verdict(chunk: str, payload: bytes, pattern: str) -> str:
    """The world's reply reason (it measures for a valid or empty request of agent 1..N)."""
    try:
        agent = wire.agent_of_key(f"{pattern[:-2]}/{chunk}", pattern)
        if agent > N:
            return "bad_agent"
        if payload and wire.decode(payload, wire.BearingRequest).agent != agent:
            return "bad_agent"
    except wire.WireError as exc:
        return exc.reason
    return "accepted"


def command_verdict(i: int, payload: bytes) -> str:
    """The radio bridge's counter (the template's seq is fresh: a plausible command of agent i
    with it would be flown)."""
    try:
        cmd = wire.decode(payload, wire.VelocityCommand)
    except wire.WireError:
        return "bad_commands"
    if not bridge.plausible(cmd):
        return "bad_commands"
    return "wrong_agent" if cmd.agent != i else "accepted"


def pose_verdict(i: int, payload: bytes) -> str:
    """Agent i's counter (the template's seq 0 is older than any pose it has)."""
    try:
        pose = wire.decode(payload, wire.Pose)
    except wire.WireError:
        return "bad_inputs"
    return "stale_poses" if pose.agent != i or pose.seq == 0 else "accepted"


def status_verdict(i: int, payload: bytes) -> str:
    try:
        msg = wire.decode(payload, wire.VehicleStatus)
    except wire.WireError:
        return "bad_inputs"
    return "bad_inputs" if msg.agent != i else "accepted"


def vehicle_effect(i: int, data: bytes) -> Counter[str]:
    """Counters of emulated vehicle i that the datagram ``data`` moves; ``accepted`` counts
    what the vehicle would act on."""
    msgs, bad, unknown = parse_datagram(data)
    c = Counter(rx_datagrams=1, rx_packets=len(msgs), bad_data=bad, unknown_packets=unknown)
    for m in msgs:
        mid = m.get_msgId()
        targeted = mid in (
            mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
            mavlink2.MAVLINK_MSG_ID_COMMAND_LONG,
        )
        if targeted and m.target_system not in (0, i):
            c["other_sysid"] += 1
        elif mid == mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            c["accepted" if decode_setpoint(m) is not None else "setpoints_rejected"] += 1
        elif mid == mavlink2.MAVLINK_MSG_ID_COMMAND_LONG:
            c["commands"] += 1
            refused = isinstance(decode_command(m, 0.0), MavResult)
            c["commands_denied" if refused else "accepted"] += 1
        else:
            c["unhandled"] += 1
    return c


def radio_effect(data: bytes) -> Counter[str]:
    """The datagram sent to each of the bridge's N sockets (systems 1..N): what it counts."""
    c: Counter[str] = Counter()
    for s in range(1, N + 1):
        d = Decoder(system=s)
        c["accepted"] += len(d.feed(data))
        c.update(bad_data=d.bad_data, foreign_messages=d.foreign)
    return c


# =============================================================================== MAVLink junk

_ENC = mavlink2.MAVLink(None, srcSystem=ROGUE_SYSID, srcComponent=ROGUE_COMP)
_ENC1 = mavlink1.MAVLink(None, srcSystem=ROGUE_SYSID, srcComponent=ROGUE_COMP)
F32 = st.floats(-100, 100, width=32)
VEL_MASK = 0b0000_1100_0111  # position and acceleration ignored: velocity only
POS_MASK = 0b0000_1111_1000  # velocity and acceleration ignored: position only
OTHER_SYSIDS = (1, 2, 3, 4, 99, 255)


def _pack(msg: Any, enc: Any = _ENC) -> bytes:
    return bytes(msg.pack(enc))


@st.composite
def bad_setpoint(draw: st.DrawFn, target: int) -> bytes:
    """SET_POSITION_TARGET_LOCAL_NED with a NaN / infinite value, a frame or mask the vehicle
    does not support, or (finite) for another system."""
    how = draw(st.sampled_from(["non_finite", "frame", "mask", "other_sysid"]))
    vals = [draw(F32) for _ in range(6)]
    mask, frame, tgt = draw(st.sampled_from([VEL_MASK, POS_MASK])), 1, target  # 1: LOCAL_NED
    if how == "non_finite":
        k = draw(st.integers(0, 5))
        vals[k] = draw(NON_FINITE)
        mask = VEL_MASK if k >= 3 else POS_MASK
    elif how == "frame":
        frame = draw(st.sampled_from([mavlink2.MAV_FRAME_BODY_NED, mavlink2.MAV_FRAME_GLOBAL]))
    elif how == "mask":
        mask = draw(st.sampled_from([0, 0xFFF, 0b0000_0011_1111]))
    else:
        tgt = draw(st.sampled_from([t for t in OTHER_SYSIDS if t != target]))
    return _pack(
        _ENC.set_position_target_local_ned_encode(
            0, tgt, 1, frame, mask, *vals, 0.0, 0.0, 0.0, 0.0, 0.0
        )
    )


@st.composite
def bad_command(draw: st.DrawFn, target: int) -> bytes:
    """COMMAND_LONG to refuse: ARM_DISARM with param1 neither 0 nor 1, DO_SET_MODE with NaN,
    an unsupported command, or LAND for another system."""
    how = draw(st.sampled_from(["arm", "mode", "unsupported", "other_sysid"]))
    params = [draw(F32) for _ in range(7)]
    tgt, command = target, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
    if how == "arm":
        params[0] = draw(NON_FINITE | st.sampled_from([0.5, 2.0, -1.0]))
    elif how == "mode":
        command = mavlink2.MAV_CMD_DO_SET_MODE
        params[draw(st.integers(0, 2))] = draw(NON_FINITE)
    elif how == "unsupported":
        command = draw(st.integers(0, 65535).filter(lambda c: c not in (21, 176, 400, 31010)))
    else:
        tgt = draw(st.sampled_from([t for t in OTHER_SYSIDS if t != target]))
        command = mavlink2.MAV_CMD_NAV_LAND
    return _pack(_ENC.command_long_encode(tgt, 1, command, 0, *params))


def heartbeat(v1: bool = False) -> bytes:
    """A ground station's HEARTBEAT (MAVLink 2, or 1), from the rogue's system id."""
    enc = _ENC1 if v1 else _ENC
    return _pack(enc.heartbeat_encode(6, 8, 0, 0, 0, 3), enc)


@st.composite
def bad_telemetry(draw: st.DrawFn) -> bytes:
    """LOCAL_POSITION_NED or ATTITUDE with a NaN / inf field from a vehicle's system id."""
    enc = mavlink2.MAVLink(None, srcSystem=draw(st.integers(1, N)), srcComponent=1)
    vals = [draw(F32) for _ in range(6)]
    vals[draw(st.integers(0, 5))] = draw(NON_FINITE)
    if draw(st.booleans()):
        return _pack(enc.local_position_ned_encode(0, *vals), enc)
    return _pack(enc.attitude_encode(0, *vals), enc)


UNKNOWN_ID = st.builds(
    lambda msgid, body: (
        bytes([0xFD, len(body), 0, 0, 0, ROGUE_SYSID, ROGUE_COMP])
        + msgid.to_bytes(3, "little")
        + body
        + b"\0\0"
    ),
    st.integers(20_000, 2**24 - 1),
    st.binary(max_size=40),
)


@st.composite
def mutated(draw: st.DrawFn, frames: st.SearchStrategy[bytes]) -> bytes:
    """A frame with 1..4 corruptions: byte flips, truncation, inserted bytes, a wrong length."""
    f = bytearray(draw(frames))
    for _ in range(draw(st.integers(1, 4))):
        how = draw(st.sampled_from(["flip", "truncate", "insert", "length"]))
        if how == "flip" and f:
            f[draw(st.integers(0, len(f) - 1))] ^= draw(st.integers(1, 255))
        elif how == "truncate":
            del f[draw(st.integers(0, len(f))) :]
        elif how == "insert":
            k = draw(st.integers(0, len(f)))
            f[k:k] = draw(st.binary(min_size=1, max_size=16))
        elif how == "length" and len(f) > 1:
            f[1] = draw(st.integers(0, 255))
    return bytes(f)


def vehicle_datagrams(how: str, i: int) -> st.SearchStrategy[bytes]:
    frames = {
        "setpoint": bad_setpoint(i),
        "command": bad_command(i),
        "unknown_id": UNKNOWN_ID,
        "heartbeat": st.sampled_from([heartbeat(), heartbeat(v1=True)]),
        "random": st.binary(min_size=1, max_size=300),
    }
    any_frame = st.one_of(*frames.values())
    frames["big"] = st.integers(2_000, 65_507).map(lambda n: random.Random(n).randbytes(n))
    frames["mutated"] = mutated(any_frame)
    frames["several"] = st.lists(any_frame | mutated(any_frame), min_size=2, max_size=4).map(
        b"".join
    )
    return frames[how]


VEHICLE_CLASSES = (
    "setpoint",
    "command",
    "unknown_id",
    "heartbeat",
    "random",
    "big",
    "mutated",
    "several",
)
RADIO_FRAMES = {
    "telemetry": bad_telemetry(),
    "foreign": bad_setpoint(1) | st.just(heartbeat()),
    "unknown_id": UNKNOWN_ID,
    "random": st.binary(min_size=1, max_size=300),
}
RADIO_FRAMES["mutated"] = mutated(st.one_of(*RADIO_FRAMES.values()))
RADIO_FRAMES["several"] = st.lists(st.one_of(*RADIO_FRAMES.values()), min_size=2, max_size=4).map(
    b"".join
)


# =============================================================================== the rogue


@dataclass
class Ledger:
    """What was sent, by the counter that must count it."""

    cloud: Counter[str] = field(default_factory=Counter)
    bearing: Counter[str] = field(default_factory=Counter)
    radio: Counter[str] = field(default_factory=Counter)
    agents: dict[int, Counter[str]] = field(
        default_factory=lambda: {i: Counter() for i in range(1, N + 1)}
    )
    vehicles: dict[int, Counter[str]] = field(
        default_factory=lambda: {i: Counter() for i in range(1, N + 1)}
    )
    radio_mavlink: Counter[str] = field(default_factory=Counter)


@dataclass(frozen=True, slots=True)
class Access:
    """An ``access`` event of an agent: the row it then uploads has ``tau = t``."""

    t: float
    omega: float
    tau_next: float


_ACCESS = re.compile(r"omega=(\S+) tau_next=(\S+)")


class Rogue:
    """A Zenoh client and a UDP socket that send junk, and watch metrics, access events, the
    agents' commands and poses (callbacks only store)."""

    def __init__(self, cfg: DeployConfig) -> None:
        self.cfg, self.p = cfg, cfg.key_prefix
        self.session = open_session(client_config([cfg.zenoh.router]), 10.0)
        # the access channel is served on the cloud's direct link when the fleet has one
        at = cfg.cloud_direct
        self.channel = open_session(client_config([at]), 10.0) if at else self.session
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.bind(("127.0.0.1", 0))
        self.udp.settimeout(0.2)
        self.ledger = Ledger()
        self._lock = threading.Lock()
        self._metrics: dict[str, tuple[float, dict[str, Any]]] = {}
        self.accesses: dict[int, list[Access]] = {i: [] for i in range(1, N + 1)}
        self.commands: dict[int, wire.VelocityCommand] = {}
        self.poses: dict[int, wire.Pose] = {}
        self._tag = 0
        p = self.p
        self._subs = [
            self.session.declare_subscriber(key, direct(self._on(cls, keep)))
            for key, cls, keep in (
                (f"{p}/metrics/**", wire.Metrics, self._metric),
                (wire.event_key(p, "*"), wire.AgentEvent, self._event),
                (wire.cmd_key(p, "*"), wire.VelocityCommand, self._first),
                (wire.pose_key(p, "*"), wire.Pose, self._first),
            )
        ]

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        if self.channel is not self.session:
            self.channel.close()
        self.session.close()
        self.udp.close()

    # -- watching ---------------------------------------------------------------------------
    @staticmethod
    def _on(cls: type, keep: Callable[[Any], None]) -> Callable[[Any], None]:
        def callback(sample: Any) -> None:
            try:
                msg = wire.decode(sample.payload.to_bytes(), cls)
            except wire.WireError:
                return
            keep(msg)

        return callback

    def _metric(self, m: wire.Metrics) -> None:
        with self._lock:
            self._metrics[f"{m.role}/{m.name}"] = (time.monotonic(), dict(m.values))

    def _event(self, e: wire.AgentEvent) -> None:
        found = _ACCESS.search(e.detail)
        if e.kind == "access" and 1 <= e.agent <= N and found:
            with self._lock:
                self.accesses[e.agent].append(Access(e.t, float(found[1]), float(found[2])))

    def _first(self, msg: wire.VelocityCommand | wire.Pose) -> None:
        """Keep each agent's first command and pose (the legit streams: seq > 1)."""
        if 1 <= msg.agent <= N and 1 < msg.seq < 2**62:
            command = isinstance(msg, wire.VelocityCommand)
            book: dict[int, Any] = self.commands if command else self.poses
            book.setdefault(msg.agent, msg)

    def metric(self, name: str, since: float = -math.inf) -> dict[str, Any] | None:
        """The latest metrics of ``role/name`` received after ``since`` [monotonic s]."""
        with self._lock:
            got = self._metrics.get(name)
        return got[1] if got is not None and got[0] > since else None

    def wait_metric(self, name: str, since: float = -math.inf) -> dict[str, Any]:
        deadline = time.monotonic() + SETTLE_S
        while (m := self.metric(name, since)) is None:
            assert time.monotonic() < deadline, f"no metrics from {name}"
            time.sleep(0.05)
        return m

    # -- sending ----------------------------------------------------------------------------
    def put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)

    def channel_put(self, key: str, payload: bytes) -> None:
        self.channel.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)

    def get(self, selector: str, payload: bytes | None) -> list[Any]:
        return list(self.session.get(selector, payload=payload, timeout=GET_TIMEOUT_S))

    def datagram(self, i: int, data: bytes) -> None:
        self.udp.sendto(data, ("127.0.0.1", self.cfg.vehicles.port(i)))
        self.ledger.vehicles[i].update(vehicle_effect(i, data))

    def probe_vehicle(self, i: int) -> None:
        """A round trip to vehicle i: once its ACK is back, every earlier datagram was read."""
        self._tag = self._tag % 200 + 1
        enc = mavlink2.MAVLink(None, srcSystem=ROGUE_SYSID, srcComponent=self._tag)
        probe = _pack(enc.command_long_encode(i, 1, PROBE_COMMAND, 0, 0, 0, 0, 0, 0, 0, 0), enc)
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        for _attempt in range(3):
            self.datagram(i, probe)
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                try:
                    data = self.udp.recv(65535)
                except TimeoutError:
                    continue
                for m in parser.parse_buffer(data) or []:
                    if (
                        m.get_msgId() == mavlink2.MAVLINK_MSG_ID_COMMAND_ACK
                        and m.command == PROBE_COMMAND
                        and m.target_component == self._tag
                        and m.get_srcSystem() == i
                    ):
                        return
        raise AssertionError(f"vehicle {i} does not answer MAVLink any more")


# =============================================================================== the barrage
# One function per boundary; each checks the replies there and then and books what the
# counters must show at the end.

UPLOAD = template(wire.RowUpload(7, CloudRow(1, -5.0, (0.6, 0.8), 0.5, -4.0)))
READ = template(wire.RowRequest(8, 2))
BEARING_REQUEST = template(wire.BearingRequest(1, 1.0))


def _error_reason(reply: Any) -> str | None:
    """The reason of an error reply (None for a successful one)."""
    if reply.err is None:
        return None
    return str(wire.decode(reply.err.payload.to_bytes(), wire.ErrorReply).reason)


def _check_ack(reply: wire.CloudReply, reason: str) -> None:
    """A refusing ``WriteAck`` with the expected reason."""
    ack = reply.body
    assert isinstance(ack, wire.WriteAck), ack
    assert not ack.accepted and ack.reason == reason, ack


NESTED = ("non_finite", "beyond_f32", "agent")
"""Classes of junk that need number or agent fields: an upload has them in its row."""


def _channel_cases(how: str, base: dict[str, Any]) -> st.SearchStrategy[tuple[str, bytes]]:
    """(key chunk, junk of class ``how``) for the access channel; an upload's row is
    corrupted inside the upload for the classes in :data:`NESTED`."""
    if how == "key":
        return st.tuples(JUNK_CHUNKS, payloads("random", base) | st.just(pack(base)))
    junk = payloads(how, base)
    if how in NESTED and "row" in base:
        junk = payloads(how, base["row"]).map(
            lambda row: pack({**base, "row": msgpack.unpackb(row, raw=False)})
        )
    return st.tuples(st.integers(1, N).map(str), junk)


def attack_cloud(rogue: Rogue) -> None:
    rows = wire.row_key(rogue.p, "*")

    def read(case: tuple[str, str]) -> None:  # rows that do not exist; junk reader parameters
        chunk, reader = case
        replies = rogue.get(f"{rows[:-2]}/{chunk}?reader={reader}", None)
        rogue.ledger.cloud["bad_agent"] += 1
        assert len(replies) == 1 and _error_reason(replies[0]) == "bad_agent"
        replies = rogue.get(f"{wire.row_key(rogue.p, 1)}?reader={reader}", None)
        assert len(replies) == 1 and replies[0].ok is not None
        assert wire.decode(replies[0].ok.payload.to_bytes(), CloudRow).agent == 1

    requests = wire.request_key(rogue.p, "*")

    def request(case: tuple[str, bytes]) -> None:  # on the access channel: no reply to junk
        chunk, payload = case
        reason = channel_verdict(chunk, payload, requests)
        assume(reason != "accepted")
        rogue.channel_put(f"{requests[:-2]}/{chunk}", payload)
        rogue.ledger.cloud[reason] += 1

    for how in (*PAYLOAD_CLASSES, "key"):
        run_examples(_channel_cases(how, UPLOAD), request)
    run_examples(_channel_cases("agent", READ), request)
    others = [pack(BEARING_REQUEST), wire.encode(CloudRow(1, -5.0, (0.6, 0.8), 0.5, -4.0))]
    run_examples(st.tuples(st.integers(1, N).map(str), st.sampled_from(others)), request)
    run_examples(st.tuples(JUNK_CHUNKS, st.text(KEY_ALPHABET + "=;&%", max_size=12)), read)


def replay_rows(rogue: Rogue, old: dict[int, CloudRow]) -> None:
    """Rows the agents wrote earlier, uploaded again on the access channel: on their own
    agent's key (stale) and on another agent's (key_mismatch)."""
    replies: dict[int, wire.CloudReply] = {}
    done = threading.Condition()

    def on_reply(sample: Any) -> None:
        try:
            reply = wire.decode(sample.payload.to_bytes(), wire.CloudReply)
        except wire.WireError:
            return
        with done:
            replies[reply.req] = reply
            done.notify_all()

    sub = rogue.channel.declare_subscriber(wire.reply_key(rogue.p, "*"), direct(on_reply))
    try:
        sent: dict[int, str] = {}
        for i, row in old.items():
            for asker, reason in ((i, "stale"), (i % N + 1, "key_mismatch")):
                req = REPLAY_REQ + len(sent)
                upload = wire.encode(wire.RowUpload(req, row))
                rogue.channel_put(wire.request_key(rogue.p, asker), upload)
                sent[req] = reason
                rogue.ledger.cloud[reason] += 1
        with done:
            assert done.wait_for(lambda: sent.keys() <= replies.keys(), SETTLE_S), replies
        for req, reason in sent.items():
            _check_ack(replies[req], reason)
    finally:
        sub.undeclare()


def attack_bearing(rogue: Rogue) -> None:
    pattern = wire.bearing_key(rogue.p, "*")

    def query(case: tuple[str, bytes]) -> None:
        chunk, payload = case
        reason = bearing_verdict(chunk, payload, pattern)
        assume(reason != "accepted")
        replies = rogue.get(f"{pattern[:-2]}/{chunk}", payload)
        rogue.ledger.bearing[reason] += 1
        assert len(replies) == 1, f"{len(replies)} bearing replies"
        assert _error_reason(replies[0]) == reason

    for how in PAYLOAD_CLASSES:
        run_examples(st.tuples(st.integers(1, N).map(str), payloads(how, BEARING_REQUEST)), query)
    run_examples(st.tuples(JUNK_CHUNKS, st.just(b"") | payloads("random", BEARING_REQUEST)), query)


def attack_clock(rogue: Rogue) -> None:
    """The world's clock takes no input: junk payloads and key chunks each get one reading
    (read-only, nothing to corrupt; the ACL limits who may ask)."""
    pattern = wire.clock_key(rogue.p, "*")

    def query(case: tuple[str, bytes]) -> None:
        chunk, payload = case
        replies = rogue.get(f"{pattern[:-2]}/{chunk}", payload)
        assert len(replies) == 1, f"{len(replies)} clock replies"
        reading = wire.decode(replies[0].ok.payload.to_bytes(), wire.ClockReading)
        assert math.isfinite(reading.t)

    run_examples(
        st.tuples(
            st.integers(1, N).map(str) | JUNK_CHUNKS,
            st.just(b"") | payloads("random", BEARING_REQUEST),
        ),
        query,
    )


def attack_subscribers(rogue: Rogue) -> None:
    """Junk on the keys the radio bridge and the agents subscribe to."""

    def behind(i: int) -> int:  # the agent whose neighbour is i
        return (i - 2) % N + 1

    boundaries = (
        (
            wire.cmd_key,
            lambda i: wire.VelocityCommand(i, 1.0, 0.1, 0.2, 0.0, 2**62, 0.9),
            command_verdict,
            lambda i: [rogue.ledger.radio],
        ),
        (
            wire.pose_key,
            lambda i: wire.Pose(i, 1.0, 1.0, 0.0, 1.0, 0),
            pose_verdict,
            lambda i: [rogue.ledger.agents[i]],
        ),
        # vehicle i's status is heard by agent i and by the agent behind it
        (
            wire.status_key,
            lambda i: wire.VehicleStatus(i, 1.0, True, "OFFBOARD", True, 1, 1, 1, "fresh", 0.0),
            status_verdict,
            lambda i: [rogue.ledger.agents[i], rogue.ledger.agents[behind(i)]],
        ),
    )
    for key, make, verdict, books in boundaries:

        def put(
            case: tuple[int, bytes], key: Any = key, verdict: Any = verdict, books: Any = books
        ) -> None:
            i, payload = case
            counter = verdict(i, payload)
            assume(counter != "accepted")
            rogue.put(key(rogue.p, i), payload)
            for book in books(i):
                book[counter] += 1

        for how in PAYLOAD_CLASSES:
            if not (key is wire.status_key and how == "beyond_f32"):  # a status has no limits
                run_examples(per_agent(how, make), put)
    run_examples(  # the launcher's observer listens to the events
        st.tuples(st.integers(1, N), st.binary(max_size=300) | NON_MAPS.map(pack)),
        lambda case: rogue.put(wire.event_key(rogue.p, case[0]), case[1]),
    )


def replay_streams(rogue: Rogue) -> None:
    """Old commands and poses of the agents, sent again; junk on keys nobody hears; tokens
    coming and going on the agents' liveliness keys."""
    for i in range(1, N + 1):
        rogue.put(wire.cmd_key(rogue.p, i), wire.encode(rogue.commands[i]))
        rogue.ledger.radio["dropped_old"] += 1
        rogue.put(wire.pose_key(rogue.p, i), wire.encode(rogue.poses[i]))
        rogue.ledger.agents[i]["stale_poses"] += 1
        for _ in range(2):
            alive = wire.alive_key(rogue.p, "agent", str(i))
            rogue.session.liveliness().declare_token(alive).undeclare()
    for chunk in ("0", "-1", str(N + 1), str(10**9), "abc"):
        for kind in ("radio/cmd", "mocap/pose", "radio/status"):
            rogue.put(f"{rogue.p}/{kind}/{chunk}", b"\xc1")


def attack_vehicles(rogue: Rogue) -> None:
    def send(datagrams: tuple[bytes, ...]) -> None:  # one for each vehicle 1..N
        assume(all(vehicle_effect(i, d)["accepted"] == 0 for i, d in enumerate(datagrams, 1)))
        for i, data in enumerate(datagrams, 1):
            rogue.datagram(i, data)
        for i in range(1, N + 1):
            rogue.probe_vehicle(i)

    for how in VEHICLE_CLASSES:
        run_examples(st.tuples(*(vehicle_datagrams(how, i) for i in range(1, N + 1))), send)


def attack_radio_mavlink(rogue: Rogue, ports: list[int]) -> None:
    def send(data: bytes) -> None:
        effect = radio_effect(data)
        assume(effect["accepted"] == 0)
        for port in ports:
            rogue.udp.sendto(data, ("127.0.0.1", port))
        rogue.ledger.radio_mavlink.update(effect)

    for frames in RADIO_FRAMES.values():
        run_examples(frames, send)


# =============================================================================== the run


@dataclass
class Outcome:
    cfg: DeployConfig
    run_dir: Path
    ledger: Ledger
    alive_after: dict[str, bool]
    barrage: tuple[float, float]  # mission times of its start and end [s]
    rows: dict[str, dict[int, CloudRow | None]]  # "before", "after" the barrage, "final"
    accesses: dict[int, list[Access]]
    before: dict[str, dict[str, Any]]  # metrics before the barrage, by role/name
    cloud_final: dict[str, Any]
    codes: dict[str, int | None]
    observer_accesses: dict[int, list[float]]
    tail: list[tuple[float, list[float], list[float]]]  # (t, distance errors, angles)
    files: dict[str, Any]  # metrics/*.json, "db_rows", "db_rejects"


def _wait_rows(cfg: DeployConfig, ok: Callable[[dict[int, Any]], bool]) -> dict[int, Any]:
    deadline = time.monotonic() + SETTLE_S
    while not ok(rows := status.collect(cfg)["rows"]):
        assert time.monotonic() < deadline, f"cloud rows never got there: {rows}"
        time.sleep(0.1)
    return rows


def _settle_cloud(rogue: Rogue, before: dict[str, Any]) -> None:
    """Wait until the cloud has counted (at least) what was sent: puts have no reply."""
    want = {
        f"rejected.{r}": n + int(before.get(f"rejected.{r}", 0))
        for r, n in rogue.ledger.cloud.items()
    }
    deadline = time.monotonic() + SETTLE_S
    while not all(int((rogue.metric("cloud/main") or {}).get(k, 0)) >= n for k, n in want.items()):
        assert time.monotonic() < deadline, f"cloud counters never reached {want}"
        time.sleep(0.1)


def _read_files(run_dir: Path) -> dict[str, Any]:
    out: dict[str, Any] = {
        p.stem: json.loads(p.read_text()) for p in (run_dir / "metrics").glob("*.json")
    }
    db = sqlite3.connect(str(run_dir / "cloud.sqlite"))
    try:
        cur = db.execute("SELECT agent, tau, phi_x, phi_y, omega, tau_next FROM rows")
        out["db_rows"] = {a: CloudRow(a, t, (x, y), om, tn) for a, t, x, y, om, tn in cur}
        out["db_rejects"] = dict(
            db.execute(
                "SELECT reason, COUNT(*) FROM access_log WHERE what = 'reject' GROUP BY reason"
            ).fetchall()
        )
    finally:
        db.close()
    return out


@pytest.fixture(scope="module")
def outcome(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Outcome]:
    # input validation, not authentication (tests/faults/test_security.py): the rogue may
    # write every key, so the fleet runs with its access control off
    cfg = fleet_config(
        N,
        fleet__kappa="1.0",
        fleet__alpha="0.5",
        vehicles__model="single_integrator",
        zenoh__auth__enabled="false",
    )
    run_dir = tmp_path_factory.mktemp("bad_input") / "run"
    with Fleet(cfg, run_dir, recording=False) as fleet:
        rogue = Rogue(cfg)
        try:
            old = _wait_rows(cfg, lambda r: all(r.get(i) for i in range(1, N + 1)))
            _wait_rows(cfg, lambda r: all(r[i].tau > old[i].tau for i in range(1, N + 1)))
            deadline = time.monotonic() + SETTLE_S
            while len(rogue.commands) < N or len(rogue.poses) < N:
                assert time.monotonic() < deadline, "no commands or poses seen"
                fleet.pump(0.05)
            names = ["cloud/main", f"radio/{RADIO}", *(f"world/vehicle-{i}" for i in AGENTS)]
            before = {name: rogue.wait_metric(name) for name in names}
            radio_pid = fleet.sup.children[f"radio-{RADIO}"].pid
            ports = sorted(
                c.laddr.port
                for c in psutil.Process(radio_pid).net_connections("udp4")
                if c.laddr.ip == "127.0.0.1"
            )
            assert len(ports) == N, ports
            rows_before = status.collect(cfg)["rows"]
            t0 = fleet.mission_time()
            for attack in (
                lambda: attack_cloud(rogue),
                lambda: replay_rows(rogue, old),
                lambda: attack_bearing(rogue),
                lambda: attack_clock(rogue),
                lambda: attack_subscribers(rogue),
                lambda: replay_streams(rogue),
                lambda: attack_vehicles(rogue),
                lambda: attack_radio_mavlink(rogue, ports),
            ):
                attack()
                fleet.pump(0.05)
            t1 = fleet.mission_time()
            alive_after = {name: child.alive() for name, child in fleet.sup.children.items()}
            rows_after = status.collect(cfg)["rows"]
            t_end = max(t1 + AFTER_S, END_S)
            while fleet.mission_time() < t_end:
                fleet.pump(0.2)
            _settle_cloud(rogue, before["cloud/main"])
            codes = {f"agent-{i}": fleet.sup.children[f"agent-{i}"].stop() for i in range(1, N + 1)}
            stopped = time.monotonic()
            rows_final = status.collect(cfg)["rows"]
            cloud_final = rogue.wait_metric("cloud/main", since=stopped + 0.1)
        finally:
            rogue.close()
        codes.update(fleet.stop())
        yield Outcome(
            cfg=cfg,
            run_dir=run_dir,
            ledger=rogue.ledger,
            alive_after=alive_after,
            barrage=(t0, t1),
            rows={"before": rows_before, "after": rows_after, "final": rows_final},
            accesses=rogue.accesses,
            before=before,
            cloud_final=cloud_final,
            codes=codes,
            observer_accesses=dict(fleet.observer.accesses),
            tail=[s for s in fleet.observer.series() if t_end - 3.0 < s[0] < t_end],
            files=_read_files(run_dir),
        )


# =============================================================================== the checks


def test_nothing_crashed(outcome: Outcome) -> None:
    assert all(outcome.alive_after.values()), outcome.alive_after
    assert all(code == 0 for code in outcome.codes.values()), outcome.codes
    for log in sorted((outcome.run_dir / "logs").glob("*.log")):
        assert "Traceback" not in log.read_text(errors="replace"), f"traceback in {log.name}"


def test_every_class_of_junk_reached_its_boundary(outcome: Outcome) -> None:
    led = outcome.ledger
    schema = wire.REASONS - {"out_of_range", "not_unit"}  # rows and requests have no counts
    assert schema | {"not_unit", "key_mismatch", "stale"} <= set(led.cloud), led.cloud
    assert schema <= set(led.bearing), led.bearing
    assert {"bad_commands", "wrong_agent", "dropped_old"} <= set(led.radio), led.radio
    assert led.cloud["too_large"] >= EXAMPLES and led.bearing["too_large"] >= EXAMPLES // 2
    for i in range(1, N + 1):
        assert led.agents[i]["bad_inputs"] > 0 and led.agents[i]["stale_poses"] > 0, i
        assert all(
            led.vehicles[i][c] > 0
            for c in (
                "bad_data",
                "unknown_packets",
                "other_sysid",
                "setpoints_rejected",
                "commands_denied",
                "unhandled",
            )
        ), (i, led.vehicles[i])
    assert led.radio_mavlink["bad_data"] > 0 and led.radio_mavlink["foreign_messages"] > 0


def test_cloud_counted_every_rejection(outcome: Outcome) -> None:
    before, final = outcome.before["cloud/main"], outcome.files["cloud"]  # metrics at shutdown
    for reason, sent in outcome.ledger.cloud.items():
        name = f"rejected.{reason}"
        grown = int(final.get(name, 0)) - int(before.get(name, 0))
        if reason == "stale":  # a late retry of an agent is stale too
            assert grown >= sent, (reason, grown, sent)
        else:
            assert grown == sent, (reason, grown, sent)
        assert outcome.files["db_rejects"].get(reason, 0) == final[name], reason  # access log
        assert outcome.cloud_final[name] == final[name], reason  # the last live metrics
    assert outcome.cloud_final["dropped"] == 0 and final["rows"] == N


def _written_at(row: CloudRow, accesses: list[Access]) -> bool:
    """``row`` is what its agent uploaded at one of ``accesses`` (events print 4 and 3 decimals)."""
    return any(
        a.t == row.tau
        and abs(a.omega - row.omega) <= 6e-5
        and abs(a.tau_next - row.tau_next) <= 6e-4
        for a in accesses
    )


def test_store_holds_only_what_the_agents_wrote(outcome: Outcome) -> None:
    rows = outcome.rows
    for i in range(1, N + 1):
        before, after, final = rows["before"][i], rows["after"][i], rows["final"][i]
        assert before is not None and after is not None and final is not None
        assert before.tau <= after.tau <= final.tau
        assert after == before or _written_at(after, outcome.accesses[i]), after
        assert _written_at(final, outcome.accesses[i][-2:]), (final, outcome.accesses[i][-2:])
    assert outcome.files["db_rows"] == rows["final"]


def test_fleet_keeps_accessing_and_converges(outcome: Outcome) -> None:
    t0, t1 = outcome.barrage
    for i in range(1, N + 1):
        ts = outcome.observer_accesses[i]
        assert sum(t0 <= t < t1 for t in ts) >= 0.5 * (t1 - t0), f"agent {i}, barrage"
        assert sum(t >= t1 for t in ts) >= 0.5 * AFTER_S, f"agent {i}, after"
    # converged over the last 3 s: the median sample within 5 % of D* and of 2 pi / N (a
    # scheduling stall of 0.1-0.3 s on a shared machine throws single samples further off)
    assert len(outcome.tail) > 30, "no poses at the end"
    dist = sorted(max(abs(d) for d in ds) for _, ds, _ in outcome.tail)
    ang = sorted(max(abs(b - TWO_PI / N) for b in bs) for _, _, bs in outcome.tail)
    assert dist[len(dist) // 2] < 0.05 * outcome.cfg.fleet.d_star, dist
    assert ang[len(ang) // 2] < 0.05 * TWO_PI / N, ang


def test_bearing_sensor_counted_every_rejection(outcome: Outcome) -> None:
    world = outcome.files["world"]
    assert world["bearing_rejected"] == dict(outcome.ledger.bearing)
    assert world["main"]["bearing.rejected"] == outcome.ledger.bearing.total()
    assert world["main"]["inbox.dropped"] == 0


def test_radio_bridge_counted_every_bad_command(outcome: Outcome) -> None:
    values = outcome.files[f"radio-{RADIO}"]["values"]
    before, sent = outcome.before[f"radio/{RADIO}"], outcome.ledger.radio
    grown = {k: values[f"commands.{k}"] - before[f"commands.{k}"] for k in sent}
    assert grown["bad_commands"] == sent["bad_commands"]
    assert grown["wrong_agent"] == sent["wrong_agent"]
    assert grown["dropped_old"] >= sent["dropped_old"]
    assert values["commands.inbox_dropped"] == 0


def test_agents_counted_every_bad_input(outcome: Outcome) -> None:
    for i in range(1, N + 1):
        m, sent = outcome.files[f"agent-{i}"], outcome.ledger.agents[i]
        assert m["bad_inputs"] == sent["bad_inputs"], i
        assert m["shell"]["stale_poses"] >= sent["stale_poses"], i


def test_vehicles_counted_every_bad_datagram(outcome: Outcome) -> None:
    for i in range(1, N + 1):
        final = outcome.files["world"]["vehicles"][str(i)]
        before, sent = outcome.before[f"world/vehicle-{i}"], outcome.ledger.vehicles[i]
        for name in ("bad_data", "unknown_packets", "other_sysid", "setpoints_rejected"):
            assert final[name] - before[name] == sent[name], (i, name)
        for name in ("rx_datagrams", "rx_packets", "commands_denied", "unhandled"):
            assert final[name] - before[name] >= sent[name], (i, name)


def test_radio_bridge_counted_every_bad_datagram(outcome: Outcome) -> None:
    report, sent = outcome.files[f"radio-{RADIO}"], outcome.ledger.radio_mavlink
    before = outcome.before[f"radio/{RADIO}"]
    assert report["values"]["mavlink.bad_data"] - before["mavlink.bad_data"] == sent["bad_data"]
    links = [v["link"] for v in report["vehicles"].values()]
    assert sum(link["foreign_messages"] for link in links) == sent["foreign_messages"]
