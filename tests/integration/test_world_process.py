"""Real processes on loopback: a Zenoh router, ``python -m world`` and a Zenoh client.

The router and the world run as children of a :class:`deploy.launch.supervise.Supervisor` (own
process groups, logs in the test's tmp dir, always stopped at the end); readiness is their
ready file, polled with a deadline. Ports are chosen per run (bind port 0, read it, close).
A pymavlink client flies vehicle 1 over real MAVLink 2 UDP. World frame ENU (x east, y north,
z up); MAVLink LOCAL_NED (x north, y east, z down).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import queue
import signal
import socket
import statistics
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import psutil
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from deploy.base import wire
from deploy.base.config import DeployConfig, initial_positions, load_config
from deploy.base.ports import free_port, free_udp_block
from deploy.base.session import client_config, open_session
from deploy.launch.supervise import Child, Supervisor, ready_file
from tests.integration.mavlink_client import mavlink2_client

pytestmark = pytest.mark.integration

N = 3
READY_S = 20.0  # deadline for a child's ready file [s] (imports take ~1 s; CI can be slow)
GET_TIMEOUT_S = 2.0  # Zenoh get timeout [s]; scheduling stalls of ~0.2 s happen here
MOCAP_HZ = 100.0
DT_WORLD = 1.0 / 200.0
VELOCITY_MASK = (
    mavlink2.POSITION_TARGET_TYPEMASK_X_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_Z_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)


# --------------------------------------------------------------------------- ports and fixture


@dataclass
class Lab:
    sup: Supervisor
    tmp: Path
    endpoint: str
    fleet: str
    p: str
    session: Any
    world: Child
    cfg: DeployConfig
    epoch: float


def start_world(
    sup: Supervisor, tmp: Path, name: str, endpoint: str, overrides: list[str], epoch: float
) -> Child:
    ready = tmp / f"{name}.ready"
    ready.unlink(missing_ok=True)
    sets = [a for o in overrides for a in ("--set", o)]
    child = sup.start(
        name,
        [
            "world",
            *sets,
            "--connect",
            endpoint,
            "--ready-file",
            str(ready),
            "--epoch",
            repr(epoch),
            "--run-dir",
            str(tmp / name),
        ],
    )
    child.wait_ready(ready_file(ready), READY_S)
    return child


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Lab]:
    tmp = tmp_path_factory.mktemp("world")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    fleet = f"w{os.getpid()}"
    overrides = [f"fleet.n={N}", f"fleet.name={fleet}", f"vehicles.base_port={free_udp_block(N)}"]
    with Supervisor(tmp / "logs") as sup:
        router_ready = tmp / "router.ready"
        router = sup.start(
            "router",
            ["deploy.launch.router", "--listen", endpoint, "--ready-file", str(router_ready)],
        )
        router.wait_ready(ready_file(router_ready), READY_S)
        epoch = time.time()
        world = start_world(sup, tmp, "world", endpoint, overrides, epoch)
        cfg = load_config(None, dict(o.split("=", 1) for o in overrides))
        session = open_session(client_config([endpoint]), 10.0)
        try:
            yield Lab(sup, tmp, endpoint, fleet, wire.prefix(fleet), session, world, cfg, epoch)
        finally:
            session.close()


class Inbox:
    """Samples of a subscription, with their reception time [s, monotonic]."""

    def __init__(self, session: Any, key: str) -> None:
        self.items: queue.SimpleQueue[tuple[float, str, bytes]] = queue.SimpleQueue()
        self.sub = session.declare_subscriber(
            key, lambda s: self.items.put((time.monotonic(), str(s.key_expr), s.payload.to_bytes()))
        )

    def get(self, deadline: float) -> tuple[float, str, bytes] | None:
        try:
            return self.items.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            return None

    def close(self) -> None:
        self.sub.undeclare()


@contextlib.contextmanager
def subscribed(session: Any, key: str) -> Iterator[Inbox]:
    inbox = Inbox(session, key)
    try:
        yield inbox
    finally:
        inbox.close()


def first(inbox: Inbox, pred: Callable[[Any], bool], decode_as: type, timeout: float) -> Any:
    deadline = time.monotonic() + timeout
    while (item := inbox.get(deadline)) is not None:
        msg = wire.decode(item[2], decode_as)
        if pred(msg):
            return msg
    raise AssertionError(f"no matching {decode_as.__name__} within {timeout} s")


def get_one(session: Any, selector: str, payload: bytes | None = None) -> Any:
    replies = list(session.get(selector, payload=payload, timeout=GET_TIMEOUT_S))
    assert len(replies) == 1, f"{selector}: {len(replies)} replies"
    return replies[0]


def expected_bearing(cfg: DeployConfig, agent: int) -> tuple[float, float]:
    x, y = initial_positions(cfg)[agent - 1]
    dx, dy = cfg.target.x - x, cfg.target.y - y
    r = math.hypot(dx, dy)
    return (dx / r, dy / r)


# --------------------------------------------------------------------------- tests


def test_poses_at_100_hz_with_increasing_stamps(lab: Lab) -> None:
    """Each agent's pose stream: ~100 Hz on reception, stamps 10 ms apart, at rest."""
    window = 2.0  # [s]
    with subscribed(lab.session, wire.pose_key(lab.p, "*")) as inbox:
        start = inbox.get(time.monotonic() + 5.0)
        assert start is not None, "no pose within 5 s"
        t_start = start[0]
        poses: dict[int, list[wire.Pose]] = {i: [] for i in range(1, N + 1)}
        while (item := inbox.get(t_start + window)) is not None:
            if item[0] > t_start + window:
                break
            pose = wire.decode(item[2], wire.Pose)
            assert item[1] == wire.pose_key(lab.p, pose.agent)
            poses[pose.agent].append(pose)
    now_mission = time.time() - lab.epoch
    for agent, got in poses.items():
        # Reception rate: 100 Hz * 2 s = 200 samples. The world is deadline-scheduled, so
        # the count is exact at the source; at the window's edges a scheduling stall of this
        # 2-core machine (up to ~0.2 s seen under load) shifts arrivals: 15 % slack.
        assert 0.85 * MOCAP_HZ * window <= len(got) <= 1.15 * MOCAP_HZ * window, (agent, len(got))
        stamps = [p.t for p in got]
        gaps = [b - a for a, b in itertools.pairwise(stamps)]
        assert min(gaps) > 0, f"agent {agent}: stamps not increasing"
        # stamps are the physics time of the frame: multiples of the 5 ms tick, 10 ms apart
        assert statistics.median(gaps) == pytest.approx(1.0 / MOCAP_HZ, abs=1e-9)
        assert all(abs(g / DT_WORLD - round(g / DT_WORLD)) < 1e-6 for g in gaps)
        seqs = [p.seq for p in got]
        assert all(b > a for a, b in itertools.pairwise(seqs))
        # mission time: stamps track the wall clock from --epoch (within scheduling delays)
        assert now_mission - 1.0 < stamps[-1] <= now_mission + 0.05
        if agent != 1:  # vehicle 1 may be flown by another test; the others are at rest
            x, y = initial_positions(lab.cfg)[agent - 1]
            last = got[-1]
            assert (last.x, last.y, last.z) == pytest.approx(
                (x, y, lab.cfg.vehicles.altitude_m), abs=1e-9
            )


@pytest.mark.parametrize("with_payload", [True, False])
def test_bearing_is_the_unit_vector_to_the_target(lab: Lab, with_payload: bool) -> None:
    for agent in (2, 3):
        t_ask = time.time() - lab.epoch
        payload = wire.encode(wire.BearingRequest(agent, t_ask)) if with_payload else None
        reply = get_one(lab.session, wire.bearing_key(lab.p, agent), payload)
        assert reply.ok is not None, reply.err.payload.to_bytes()
        assert str(reply.ok.key_expr) == wire.bearing_key(lab.p, agent)
        b = wire.decode(reply.ok.payload.to_bytes(), wire.Bearing)
        assert b.agent == agent
        assert (b.phi_x, b.phi_y) == pytest.approx(expected_bearing(lab.cfg, agent), abs=1e-9)
        assert t_ask - 0.5 < b.t < t_ask + 0.5


@pytest.mark.parametrize(
    ("selector", "payload", "reason"),
    [
        ("bearing/1", b"\xc1junk", "undecodable"),
        ("bearing/1", wire.encode(wire.NoRow(1)), "wrong_kind"),
        ("bearing/1", wire.encode(wire.BearingRequest(2, 0.0)), "bad_agent"),
        ("bearing/99", None, "bad_agent"),
        ("bearing/01", None, "bad_key"),
    ],
)
def test_junk_requests_get_error_replies(
    lab: Lab, selector: str, payload: bytes | None, reason: str
) -> None:
    key = f"{lab.p}/world/{selector}"
    reply = get_one(lab.session, key, payload)
    assert reply.err is not None
    err = wire.decode(reply.err.payload.to_bytes(), wire.ErrorReply)
    assert err.reason == reason
    assert lab.world.alive()
    # and the sensor still answers
    ok = get_one(lab.session, wire.bearing_key(lab.p, 2))
    assert ok.ok is not None


def test_clock_reads_the_mission_time_between_the_ask_and_the_answer(lab: Lab) -> None:
    """The clock queryable, answered by the world's loop, reads the fleet's mission time (the
    wall clock from ``--epoch``): within the round trip of each get, on this one machine's
    clock (1 ms for the world's following of wall-clock steps)."""
    for _ in range(5):
        sent = time.time() - lab.epoch
        reply = get_one(lab.session, wire.clock_key(lab.p, 2))
        received = time.time() - lab.epoch
        t = wire.decode(reply.ok.payload.to_bytes(), wire.ClockReading).t
        assert sent - 1e-3 <= t <= received + 1e-3, (sent, t, received)


def test_metrics_and_liveliness(lab: Lab) -> None:
    tokens = list(
        lab.session.liveliness().get(wire.alive_key(lab.p, "world", "*"), timeout=GET_TIMEOUT_S)
    )
    assert [str(t.ok.key_expr) for t in tokens] == [wire.alive_key(lab.p, "world", "main")]
    get_one(lab.session, f"{lab.p}/world/bearing/0")  # one rejection, counted below
    with subscribed(lab.session, wire.metrics_key(lab.p, "world", "main")) as inbox:
        first(inbox, lambda m: True, wire.Metrics, 3.0)  # skip a window that began earlier
        m = first(inbox, lambda m: True, wire.Metrics, 3.0)
    v = m.values
    # Dynamics steps are deadline-scheduled: 200 per second of window whatever the loop's
    # lateness (late ticks make up with extra steps), +-1 step at the window edges: 2 %.
    # Handler runs: a loaded 2-core machine makes the loop late now and then, and a late tick
    # runs once for several steps; >= 100 Hz leaves room for that (seen: 105..200 Hz).
    assert v["tick.step_rate_hz"] == pytest.approx(200.0, rel=0.02)
    assert v["tick.rate_hz"] >= 100.0
    assert v["tick.skipped_steps"] == 0
    assert v["vehicles.emulated"] == N and v["vehicles.real"] == 0
    assert v["mocap.published"] > 0 and v["mocap.dropped"] == 0
    assert v["mocap.published"] == v["link.mocap.delivered"] == v["link.mocap.sent"]
    assert v["bearing.rejected"] >= 1
    assert "tick.late_max_ms" in v and "cpu_pct" in v
    with subscribed(lab.session, wire.metrics_key(lab.p, "world", "vehicle-2")) as inbox:
        mv = first(inbox, lambda m: True, wire.Metrics, 3.0)
    x, y = initial_positions(lab.cfg)[1]
    assert (mv.values["x"], mv.values["y"]) == pytest.approx((x, y), abs=1e-9)
    assert mv.values["armed"] is False and mv.values["mocap.published"] > 0


def test_vehicle_metrics_follow_the_main_message_on_later_ticks(lab: Lab) -> None:
    """Each period's ``vehicle-<i>`` messages go out after ``main``, a few per tick, all within
    half the period: no tick stalls on all of them."""
    stamps: dict[str, float] = {}
    with subscribed(lab.session, f"{lab.p}/metrics/world/*") as inbox:
        first(inbox, lambda m: m.name == "main", wire.Metrics, 3.0)  # a period's beginning
        main = first(inbox, lambda m: m.name == "main", wire.Metrics, 3.0)
        deadline = time.monotonic() + 3.0
        while len(stamps) < N and (item := inbox.get(deadline)) is not None:
            m = wire.decode(item[2], wire.Metrics)
            if m.name.startswith("vehicle-"):
                stamps[m.name] = m.t
    order = [stamps[f"vehicle-{i}"] for i in range(1, N + 1)]
    assert main.t < order[0], "the vehicles follow the main message"
    assert all(a < b for a, b in itertools.pairwise(order)), order  # one per tick
    # all within half the period (0.5 s) of main; a loaded machine can make ticks late
    assert order[-1] - main.t < 0.5 + 0.3


class Pilot:
    """Streams a velocity setpoint at 20 Hz while it waits for acknowledgements."""

    def __init__(self, conn: Any, sysid: int, v_ned: tuple[float, float, float]) -> None:
        self.conn, self.sysid, self.v_ned = conn, sysid, v_ned
        self.next_setpoint = 0.0

    def pump(self) -> Any:
        if time.monotonic() >= self.next_setpoint:
            self.conn.mav.set_position_target_local_ned_send(
                0,
                self.sysid,
                1,
                mavlink2.MAV_FRAME_LOCAL_NED,
                VELOCITY_MASK,
                0,
                0,
                0,
                *self.v_ned,
                0,
                0,
                0,
                0,
                0,
            )
            self.next_setpoint = time.monotonic() + 0.05
        return self.conn.recv_match(blocking=True, timeout=0.01)

    def command(self, command: int, *params: float) -> int:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.conn.mav.command_long_send(self.sysid, 1, command, 0, *p)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            msg = self.pump()
            if msg is not None and msg.get_type() == "COMMAND_ACK" and msg.command == command:
                return int(msg.result)
        raise AssertionError(f"no COMMAND_ACK for {command}")

    def fly_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.pump()


def test_mavlink_flight_moves_the_mocap_pose(lab: Lab) -> None:
    v_enu = (0.5, -0.3)  # [m/s] east, south
    port = lab.cfg.vehicles.port(1)
    with subscribed(lab.session, wire.pose_key(lab.p, 1)) as inbox, mavlink2_client(port) as conn:
        before = first(inbox, lambda m: True, wire.Pose, 3.0)
        pilot = Pilot(conn, 1, (v_enu[1], v_enu[0], 0.0))  # NED: north, east, down
        conn.mav.heartbeat_send(
            mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE
        )
        pilot.fly_for(0.2)  # a fresh setpoint stream before OFFBOARD, like PX4 wants
        offboard = pilot.command(
            mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0
        )
        assert offboard == mavlink2.MAV_RESULT_ACCEPTED
        assert (
            pilot.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            == mavlink2.MAV_RESULT_ACCEPTED
        )
        pilot.fly_for(1.5)
        start = first(inbox, lambda m: m.t >= before.t, wire.Pose, 1.0)
        while (item := inbox.get(time.monotonic())) is not None:  # the newest pose
            start = wire.decode(item[2], wire.Pose)
    dx, dy = start.x - before.x, start.y - before.y
    moved = math.hypot(dx, dy)
    # second-order model, tau_v = 0.15 s: ~0.58 m/s for ~1.5 s minus the lag -> ~0.7 m
    assert moved > 0.4, moved
    cos = (dx * v_enu[0] + dy * v_enu[1]) / (moved * math.hypot(*v_enu))
    assert cos > 0.999, (dx, dy)
    assert start.z == pytest.approx(lab.cfg.vehicles.altitude_m, abs=1e-6)


def test_sensor_and_link_impairments(lab: Lab) -> None:
    """Mocap latency + link delay, dropout and noise; bearing noise, reply delay and loss."""
    fleet = f"{lab.fleet}i"
    p = wire.prefix(fleet)
    epoch = time.time()
    overrides = [
        "fleet.n=2",
        f"fleet.name={fleet}",
        f"vehicles.base_port={free_udp_block(2)}",
        "sensors.mocap_latency_s=0.04",
        "links.mocap.delay_s=0.05",
        "sensors.mocap_dropout_p=0.3",
        "sensors.mocap_noise_std_m=0.01",
        "sensors.bearing_noise_std_rad=0.05",
        "links.bearing.delay_s=0.2",
        "links.bearing.loss_p=0.5",
    ]
    world = start_world(lab.sup, lab.tmp, "world-imp", lab.endpoint, overrides, epoch)
    cfg = load_config(None, dict(o.split("=", 1) for o in overrides))
    window = 2.0
    with subscribed(lab.session, wire.pose_key(p, 1)) as inbox:
        got: list[tuple[float, wire.Pose]] = []
        end = time.monotonic() + window
        while (item := inbox.get(end)) is not None:
            got.append((time.time() - epoch, wire.decode(item[2], wire.Pose)))
    # age at reception = latency 0.04 + link delay 0.05, released on the next 5 ms tick,
    # plus the transport (~1 ms, up to a scheduling stall): median within [0.09, 0.12] s
    ages = [t_rx - pose.t for t_rx, pose in got]
    assert 0.09 <= statistics.median(ages) <= 0.12, statistics.median(ages)
    # dropout: the kept fraction of the frames spanned, ~0.7; 5 binomial sigmas of ~200
    # frames is 0.16
    frames = got[-1][1].seq - got[0][1].seq + 1
    assert abs(len(got) / frames - 0.7) < 0.16, (len(got), frames)
    # noise: the std of x about the true x, 0.01 m; 5 sigma of a std from ~140 samples: 30 %
    x0 = initial_positions(cfg)[0][0]
    std = math.sqrt(statistics.fmean((pose.x - x0) ** 2 for _, pose in got))
    assert 0.007 < std < 0.013, std

    # 20 concurrent gets: each reply is lost with p = 0.5 (the query ends without a reply)
    # or arrives after the 0.2 s link delay, rotated by the sensor noise
    t_ask = time.monotonic()
    handlers = [lab.session.get(wire.bearing_key(p, 1), timeout=GET_TIMEOUT_S) for _ in range(20)]
    results = [list(h) for h in handlers]
    answered = [r for r in results if r]
    assert 0 < len(answered) < 20  # deterministic for the seed; P(0 or 20) = 2e-6 anyway
    assert time.monotonic() - t_ask >= 0.2
    phi = expected_bearing(cfg, 1)
    for (reply,) in answered:
        b = wire.decode(reply.ok.payload.to_bytes(), wire.Bearing)
        angle = math.atan2(phi[0] * b.phi_y - phi[1] * b.phi_x, phi[0] * b.phi_x + phi[1] * b.phi_y)
        assert 0.0 < abs(angle) < 5 * 0.05
    with subscribed(lab.session, wire.metrics_key(p, "world", "main")) as inbox:
        m = first(inbox, lambda m: m.values["bearing.queries"] >= 20, wire.Metrics, 3.0)
    v = m.values
    assert v["bearing.lost"] + v["bearing.replies"] == v["bearing.queries"] == 20
    assert v["bearing.lost"] == 20 - len(answered)
    assert v["link.bearing.dropped_loss"] == v["bearing.lost"]
    assert v["mocap.dropped"] > 0 and v["link.mocap.delayed"] == v["link.mocap.delivered"]
    assert world.stop() == 0


def test_agents_taking_every_other_frame_get_only_those_from_the_world(lab: Lab) -> None:
    """rates.agent_pose_hz = 50: the world sends each vehicle's every other frame (what the
    router's throttle would pass), and after a frame lost to dropout the next one; the
    frames it leaves out are counted, never published."""
    fleet = f"{lab.fleet}k"
    p = wire.prefix(fleet)
    overrides = [
        "fleet.n=2",
        f"fleet.name={fleet}",
        f"vehicles.base_port={free_udp_block(2)}",
        "rates.agent_pose_hz=50",
        "rates.control_hz=25",
        "sensors.mocap_dropout_p=0.2",
    ]
    world = start_world(lab.sup, lab.tmp, "world-thin", lab.endpoint, overrides, time.time())
    with subscribed(lab.session, wire.pose_key(p, 1)) as inbox:
        seqs: list[int] = []
        end = time.monotonic() + 3.0
        while (item := inbox.get(end)) is not None:
            seqs.append(wire.decode(item[2], wire.Pose).seq)
    gaps = [b - a for a, b in itertools.pairwise(seqs)]
    assert len(seqs) > 100  # ~3 s at 50/s, less the dropouts
    assert min(gaps) >= 2  # never two frames in a row: the throttle's minimum spacing
    # a gap of 2 is the plain case; 3 follows a frame dropped where one was due
    assert gaps.count(2) > 0.6 * len(gaps) and gaps.count(3) > 0
    with subscribed(lab.session, wire.metrics_key(p, "world", "main")) as inbox:
        m = first(inbox, lambda m: m.values["mocap.thinned"] > 0, wire.Metrics, 3.0)
    v = m.values
    assert v["mocap.captured"] == v["mocap.dropped"] + v["mocap.thinned"] + (
        v["mocap.published"] + v["mocap.queued"]
    ), v
    assert world.stop() == 0


def test_thinned_poses_are_spread_over_the_frames(lab: Lab) -> None:
    """rates.agent_pose_hz = 25 (every 4th frame) without dropouts: vehicle i's poses are the
    frames i - 1 mod 4, so that each frame wakes a quarter of the agents, not all of them
    every fourth frame."""
    fleet = f"{lab.fleet}s"
    p = wire.prefix(fleet)
    overrides = [
        "fleet.n=4",
        f"fleet.name={fleet}",
        f"vehicles.base_port={free_udp_block(4)}",
        "rates.agent_pose_hz=25",
        "rates.control_hz=20",
    ]
    world = start_world(lab.sup, lab.tmp, "world-spread", lab.endpoint, overrides, time.time())
    with subscribed(lab.session, wire.pose_key(p, "*")) as inbox:
        seqs: dict[int, list[int]] = {i: [] for i in range(1, 5)}
        end = time.monotonic() + 2.0
        while (item := inbox.get(end)) is not None:
            pose = wire.decode(item[2], wire.Pose)
            seqs[pose.agent].append(pose.seq)
    for i, got in seqs.items():
        assert len(got) > 25, (i, len(got))  # ~2 s at 25/s
        assert {s % 4 for s in got} == {i - 1}, (i, sorted({s % 4 for s in got}))
    assert world.stop() == 0


def test_real_vehicle_gets_no_mocap_and_bearings_from_its_pose(lab: Lab) -> None:
    base = free_udp_block(2)
    fleet = f"{lab.fleet}r"
    p = wire.prefix(fleet)
    real = f'[{{agent = 1, uri = "udpout:127.0.0.1:{base + 2}"}}]'  # never bound by the world
    overrides = [
        "fleet.n=2",
        f"fleet.name={fleet}",
        f"vehicles.base_port={base}",
        f"vehicles.real={real}",
    ]
    epoch = time.time()
    world = start_world(lab.sup, lab.tmp, "world-real", lab.endpoint, overrides, epoch)
    info = json.loads((lab.tmp / "world-real.ready").read_text())
    assert info["vehicles"] == {"2": base + 1} and info["real"] == [1]
    with subscribed(lab.session, wire.pose_key(p, "*")) as inbox:
        deadline = time.monotonic() + 0.5
        seen = set()
        while (item := inbox.get(deadline)) is not None:
            seen.add(wire.decode(item[2], wire.Pose).agent)
        assert seen == {2}, "the world publishes mocap of emulated vehicles only"

    err = get_one(lab.session, wire.bearing_key(p, 1)).err
    assert err is not None
    assert wire.decode(err.payload.to_bytes(), wire.ErrorReply).reason == "no_pose"

    lab.session.put(wire.pose_key(p, 1), b"junk")  # counted, ignored
    pose = wire.Pose(1, time.time() - epoch, 3.0, 4.0, 1.0, 0)  # on this world's clock, as mocap
    lab.session.put(wire.pose_key(p, 1), wire.encode(pose))
    deadline = time.monotonic() + 3.0
    while (reply := get_one(lab.session, wire.bearing_key(p, 1))).ok is None:
        assert time.monotonic() < deadline, "the world did not take the real vehicle's pose"
    b = wire.decode(reply.ok.payload.to_bytes(), wire.Bearing)
    assert (b.phi_x, b.phi_y) == pytest.approx((-0.6, -0.8), abs=1e-12)
    assert b.t == pose.t
    with subscribed(lab.session, wire.metrics_key(p, "world", "main")) as inbox:
        m = first(inbox, lambda m: m.values["real.poses"] >= 1, wire.Metrics, 3.0)
    assert m.values["real.poses_rejected"] == 1 and m.values["vehicles.emulated"] == 1
    assert world.stop() == 0


def test_sigterm_stops_the_world_cleanly(lab: Lab) -> None:
    overrides = ["fleet.n=2", f"fleet.name={lab.fleet}x", f"vehicles.base_port={free_udp_block(2)}"]
    world = start_world(lab.sup, lab.tmp, "world-stop", lab.endpoint, overrides, time.time())
    pid = world.pid
    world.kill(signal.SIGTERM)
    assert world.wait(10.0) == 0, world.log_tail()
    with pytest.raises(ProcessLookupError):
        os.killpg(pid, 0)  # nothing left in its process group
    assert not psutil.pid_exists(pid)
    assert not (lab.tmp / "world-stop.ready").exists()
    metrics = json.loads((lab.tmp / "world-stop" / "metrics" / "world.json").read_text())
    assert metrics["main"]["vehicles.emulated"] == 2
    assert metrics["main"]["mocap.published"] > 0
    assert set(metrics["vehicles"]) == {"1", "2"}
    # its UDP ports are released
    for i in (1, 2):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", int(overrides[2].split("=")[1]) + i - 1))
