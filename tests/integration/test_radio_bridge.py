"""``python -m radio`` as a real child process between a Zenoh router (child process) and two
emulated PX4-like vehicles (``world.mavlink_vehicle.MavlinkVehicle`` driven by a thread of this
test, so the test can read their state).  A Zenoh client session of the test publishes the
agents' VelocityCommands and listens to the bridge's VehicleStatus, poses and metrics.

Every child runs under :class:`deploy.launch.supervise.Supervisor` (teardown always stops it), readiness
is the child's ready file polled with a deadline, ports are free ports picked per test and the
key prefix is unique per test.
"""

from __future__ import annotations

import contextlib
import json
import queue
import select
import socket
import statistics
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from deploy.base import wire
from deploy.base.linkmodel import DelayLine, LinkModel, LinkModelConfig
from deploy.base.session import client_config, open_session
from deploy.launch.supervise import Child, Supervisor, ready_file
from radio import mavlink_codec as codec
from radio.transport import Transport
from world.mavlink_vehicle import MavlinkVehicle, run_vehicles
from world.offboard import Phase
from world.vehicle import VehicleParams, VehicleState

pytestmark = pytest.mark.integration

READY_S = 20.0  # deadline for a child's ready file [s]


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_until(cond: Callable[[], Any], timeout: float, what: str, poll: float = 0.01) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(poll)


# --------------------------------------------------------------------------- vehicles


@contextlib.contextmanager
def vehicles_on_consecutive_ports(
    starts: list[tuple[float, float, float]], first_sysid: int = 1
) -> Iterator[list[MavlinkVehicle]]:
    """Emulated vehicles with system ids first_sysid, first_sysid + 1, ... on UDP ports P,
    P + 1, ... (as vehicles.port(i) wants), driven by one thread at 250 Hz; stopped and closed
    on exit."""
    made: list[MavlinkVehicle] = []
    for _ in range(50):
        for v in made:
            v.close()
        made = []
        try:
            for k, start in enumerate(starts):
                port = made[0].port + k if made else 0
                made.append(
                    MavlinkVehicle(first_sysid + k, port, VehicleParams(), VehicleState(start))
                )
            break
        except OSError:
            continue
    else:
        raise RuntimeError("no consecutive free UDP ports")
    stop = threading.Event()
    thread = threading.Thread(target=run_vehicles, args=(made, 250.0, stop), daemon=True)
    thread.start()
    try:
        yield made
    finally:
        stop.set()
        thread.join(5.0)
        for v in made:
            v.close()


# --------------------------------------------------------------------------- the deployment


@dataclass
class Deployment:
    """Router + radio children, a Zenoh session, and what arrived on it."""

    sup: Supervisor
    tmp: Path
    router_port: int
    fleet: str
    epoch: float
    session: Any = None
    statuses: queue.SimpleQueue[wire.VehicleStatus] = field(default_factory=queue.SimpleQueue)
    poses: queue.SimpleQueue[wire.Pose] = field(default_factory=queue.SimpleQueue)
    metrics: queue.SimpleQueue[wire.Metrics] = field(default_factory=queue.SimpleQueue)
    seq: dict[int, int] = field(default_factory=dict)

    @property
    def p(self) -> str:
        return wire.prefix(self.fleet)

    def mission_now(self) -> float:
        return time.time() - self.epoch

    def start_radio(
        self,
        base_port: int,
        *overrides: str,
        expect_ready: list[int] | None = None,
        extra: tuple[str, ...] = (),
    ) -> Child:
        ready = self.tmp / "radio0.ready"
        sets = [
            f"fleet.name={self.fleet}",
            "fleet.n=2",
            f"vehicles.base_port={base_port}",
            *overrides,
        ]
        argv = [
            "radio",
            "--name",
            "radio0",
            "--connect",
            f"tcp/127.0.0.1:{self.router_port}",
            "--ready-file",
            str(ready),
            "--epoch",
            repr(self.epoch),
            "--run-dir",
            str(self.tmp),
            *extra,
        ]
        for s in sets:
            argv += ["--set", s]
        child = self.sup.start("radio0", argv)
        child.wait_ready(ready_file(ready), READY_S)
        info = json.loads(ready.read_text())
        assert info["ready"] == (expect_ready or [1, 2]), info
        if expect_ready is None:
            assert info["failures"] == {}, info
        return child

    def command(
        self, agent: int, vx: float, vy: float, *, seq: int | None = None, pose_age: float = 0.0
    ) -> None:
        if seq is None:
            seq = self.seq.get(agent, 0) + 1
            self.seq[agent] = seq
        now = self.mission_now()
        msg = wire.VelocityCommand(agent, now, vx, vy, 0.0, seq, now - pose_age)
        self.session.put(wire.cmd_key(self.p, agent), wire.encode(msg))

    def stream(
        self, commands: dict[int, tuple[float, float]], duration: float, rate_hz: float = 20.0
    ) -> float:
        """Publish ``commands`` (agent -> (vx, vy)) at ``rate_hz`` for ``duration`` [s];
        returns the mission time of the last command."""
        period = 1.0 / rate_hz
        t_end = time.monotonic() + duration
        next_t = time.monotonic()
        last = self.mission_now()
        while time.monotonic() < t_end:
            for agent, (vx, vy) in commands.items():
                self.command(agent, vx, vy)
            last = self.mission_now()
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))
        return last

    def wait_status(
        self, agent: int, pred: Callable[[wire.VehicleStatus], bool], timeout: float, what: str
    ) -> wire.VehicleStatus:
        def find() -> wire.VehicleStatus | None:
            while True:
                try:
                    st = self.statuses.get_nowait()
                except queue.Empty:
                    return None
                if st.agent == agent and pred(st):
                    return st

        return wait_until(find, timeout, what)


@pytest.fixture
def deployment(tmp_path: Path) -> Iterator[Deployment]:
    with Supervisor(tmp_path / "logs") as sup:
        port = free_tcp_port()
        ready = tmp_path / "router.ready"
        router = sup.start(
            "router",
            [
                "deploy.launch.router",
                "--listen",
                f"tcp/127.0.0.1:{port}",
                "--ready-file",
                str(ready),
            ],
        )
        router.wait_ready(ready_file(ready), READY_S)
        dep = Deployment(sup, tmp_path, port, f"t{uuid.uuid4().hex[:8]}", time.time())
        with open_session(client_config([f"tcp/127.0.0.1:{port}"]), 10.0) as session:
            dep.session = session
            subs = [
                session.declare_subscriber(
                    wire.status_key(dep.p, "*"),
                    lambda s: dep.statuses.put(wire.decode(s.payload.to_bytes())),
                ),
                session.declare_subscriber(
                    wire.pose_key(dep.p, "*"),
                    lambda s: dep.poses.put(wire.decode(s.payload.to_bytes())),
                ),
                session.declare_subscriber(
                    wire.metrics_key(dep.p, "radio", "radio0"),
                    lambda s: dep.metrics.put(wire.decode(s.payload.to_bytes())),
                ),
            ]
            try:
                yield dep
            finally:
                for sub in subs:
                    sub.undeclare()


def final_metrics(dep: Deployment) -> dict[str, Any]:
    path = dep.tmp / "metrics" / "radio-radio0.json"
    return json.loads(path.read_text())


# --------------------------------------------------------------------------- tests


def test_unknown_radio_name_exits_2_listing_the_names(tmp_path: Path) -> None:
    with Supervisor(tmp_path) as sup:
        child = sup.start("radio", ["radio", "--name", "nope", "--set", "fleet.n=2"])
        assert child.wait(20.0) == 2
        assert "radios: radio0" in child.log_tail()


def test_commands_fly_then_hold_stop_land_reengage_and_land_on_sigint(
    deployment: Deployment,
) -> None:
    dep = deployment
    with vehicles_on_consecutive_ports([(0.0, 0.0, 1.0), (2.0, 0.0, 1.0)]) as (v1, v2):
        radio = dep.start_radio(v1.port)
        # The start-up armed both vehicles in OFFBOARD before the ready file was written.
        assert {v1.offboard.phase, v2.offboard.phase} == {Phase.OFFBOARD}
        dep.wait_status(
            1,
            lambda s: s.armed and s.mode == "OFFBOARD" and s.link_ok,
            3.0,
            "status of vehicle 1: armed, OFFBOARD, link ok",
        )

        # Commands move each vehicle its way: 1 east, 2 north.
        p1, p2 = v1.state.position, v2.state.position
        dep.stream({1: (0.6, 0.0), 2: (0.0, 0.6)}, duration=0.6)
        # A duplicate and an older command are dropped, not applied.
        dep.command(1, -2.0, 0.0, seq=dep.seq[1])
        dep.command(1, -2.0, 0.0, seq=1)
        t_last = dep.stream({1: (0.6, 0.0), 2: (0.0, 0.6)}, duration=0.9)
        q1, q2 = v1.state.position, v2.state.position
        assert q1[0] - p1[0] > 0.4 and abs(q1[1] - p1[1]) < 0.1, (p1, q1)
        assert q2[1] - p2[1] > 0.4 and abs(q2[0] - p2[0]) < 0.1, (p2, q2)
        assert v1.state.velocity[0] > 0.4

        # A status once a second, and at once (the bridge looks at 10 Hz) when what it tells
        # the agents changes: the commands stopped at t_last, the stream holds 0.3 s later.
        while not dep.statuses.empty():
            dep.statuses.get_nowait()
        time.sleep(1.0)
        mine = [s for s in iter_queue(dep.statuses) if s.agent == 1]
        assert 1 <= len(mine) <= 3, mine
        held = [s for s in mine if s.stream == "holding"]
        assert held and held[0].t - held[0].stream_since <= 0.15, mine

        # Commands stopped: the bridge holds (zero velocity, vehicle still OFFBOARD) ...
        assert v1.offboard.phase is Phase.OFFBOARD
        assert max(abs(c) for c in v1.state.velocity) < 0.05
        # ... stops streaming at 2 s; the vehicle holds 0.5 s later and lands 2 s later.
        t_hold = wait_until(
            lambda: v1.offboard.phase is Phase.HOLD and dep.mission_now(), 4.0, "vehicle 1 in HOLD"
        )
        t_land = wait_until(
            lambda: v1.offboard.phase is Phase.LANDING and dep.mission_now(),
            3.0,
            "vehicle 1 LANDING",
        )
        assert t_hold - t_last == pytest.approx(2.5, abs=0.3)
        assert t_land - t_last == pytest.approx(4.0, abs=0.3)
        dep.wait_status(1, lambda s: s.mode == "AUTO_LAND", 2.0, "status AUTO_LAND")

        # A fresh command re-engages: mode OFFBOARD, armed, moving again.
        dep.stream({1: (0.0, -0.5)}, duration=0.2)
        status_deadline = time.monotonic() + 4.0
        while time.monotonic() < status_deadline and v1.offboard.phase is not Phase.OFFBOARD:
            dep.stream({1: (0.0, -0.5)}, duration=0.1)
        assert v1.offboard.phase is Phase.OFFBOARD
        dep.stream({1: (0.0, -0.5)}, duration=0.3)
        assert v1.state.velocity[1] < -0.2

        # SIGINT: every vehicle is told to LAND, the bridge exits 0.
        assert radio.stop() == 0
        assert v1.offboard.phase in (Phase.LANDING, Phase.DISARMED)
        assert v2.offboard.phase in (Phase.LANDING, Phase.DISARMED)

    report = final_metrics(dep)
    values = report["values"]
    assert values["commands.dropped_old"] == 2
    assert values["commands.holds"] >= 1 and values["commands.stops"] >= 1
    assert values["engages"] >= 1 and values["link.ready"] == 2
    lat = report["latency"]
    assert lat["count"] >= 40 and 0.0 <= lat["p50_s"] <= lat["p99_s"] <= lat["max_s"] < 0.5
    assert report["vehicles"]["1"]["link"]["acks_received"] >= 4


def iter_queue(q: queue.SimpleQueue[Any]) -> Iterator[Any]:
    while True:
        try:
            yield q.get_nowait()
        except queue.Empty:
            return


def test_impaired_links_telemetry_poses_and_a_real_vehicle_uri(deployment: Deployment) -> None:
    """MAVLink delay in both directions, duplicated and reordered commands, telemetry poses;
    vehicle 2 is reached through a vehicles.real "udpout" URI instead of vehicles.port(2)."""
    dep = deployment
    delay = 0.03
    with (
        vehicles_on_consecutive_ports([(1.0, 1.0, 1.0)]) as (v1,),
        vehicles_on_consecutive_ports([(-1.0, 0.0, 1.0)], first_sysid=2) as (v2,),
    ):
        radio = dep.start_radio(
            v1.port,
            f"links.mavlink.delay_s={delay}",
            "links.command.duplicate_p=0.5",
            "links.command.reorder_p=0.3",
            "links.command.reorder_delay_s=0.12",
            "vehicles.pose_source=telemetry",
            f'vehicles.real=[{{agent = 2, uri = "udpout:127.0.0.1:{v2.port}"}}]',
        )
        dep.stream({1: (0.5, 0.0), 2: (0.0, 0.5)}, duration=1.0, rate_hz=40.0)
        assert v1.state.position[0] > 1.2 and v2.state.position[1] > 0.2

        # Poses from LOCAL_POSITION_NED, in ENU, stamped with the mission time of receipt.
        time.sleep(0.5)  # the vehicle comes to a hold; take the newest pose
        poses = [p for p in iter_queue(dep.poses) if p.agent == 1]
        assert len(poses) > 20 and [p.seq for p in poses] == sorted(p.seq for p in poses)
        pose = poses[-1]
        x, y, z = v1.state.position
        assert abs(pose.x - x) < 0.3 and abs(pose.y - y) < 0.05 and abs(pose.z - z) < 0.05
        assert abs(dep.mission_now() - pose.t) < 0.5
        metrics = wait_until(lambda: next(iter_queue(dep.metrics), None), 2.0, "radio metrics")
        assert metrics.values["vehicles"] == 2
        alive = wire.alive_key(dep.p, "radio", "radio0")
        replies = list(dep.session.liveliness().get(alive, timeout=2.0))
        assert [str(r.ok.key_expr) for r in replies if r.ok is not None] == [alive]
        assert radio.stop() == 0

    values = final_metrics(dep)["values"]
    assert values["linkmodel.command.delivered"] > values["linkmodel.command.sent"]
    assert values["commands.dropped_old"] > 0
    assert values["linkmodel.mavlink_out.delivered"] > 0
    # Pose-to-setpoint latency includes the injected MAVLink delay.
    assert values["latency.p50_ms"] >= delay * 1e3


def test_statuses_are_spread_over_the_status_period(deployment: Deployment) -> None:
    """Vehicle k of n is looked at at phase k / n of each status period (0.1 s), so that one
    refresh's statuses are not all published in one turn of the loop: with two vehicles, a
    status of one lies ~50 ms from the nearest of the other (in one turn: 0 ms)."""
    dep = deployment
    with vehicles_on_consecutive_ports([(0.0, 0.0, 1.0), (2.0, 0.0, 1.0)]) as (v1, _):
        radio = dep.start_radio(v1.port)
        list(iter_queue(dep.statuses))  # the start-up's
        got: list[wire.VehicleStatus] = []

        def three_each() -> bool:  # status_refresh_s = 1 s: three refreshes in ~3 s
            got.extend(iter_queue(dep.statuses))
            return min(sum(st.agent == a for st in got) for a in (1, 2)) >= 3

        wait_until(three_each, 6.0, "three statuses of each vehicle")
        assert radio.stop() == 0
    t1 = [st.t for st in got if st.agent == 1]
    t2 = [st.t for st in got if st.agent == 2]
    gaps = [min(abs(t - u) for u in t1) for t in t2]
    # a stalled loop may look at both in one turn now and then; the median is the phase
    assert statistics.median(gaps) > 0.02, gaps


def test_with_mocap_poses_the_radio_asks_for_local_position_at_10_hz(
    deployment: Deployment,
) -> None:
    """vehicles.local_position_hz = 0 (the default), poses from the mocap, velocity commands:
    the radio only watches the link with the telemetry, so it asks each vehicle for 10
    LOCAL_POSITION_NED a second instead of the 50 it streams by default."""
    dep = deployment
    with vehicles_on_consecutive_ports([(0.0, 0.0, 1.0), (2.0, 0.0, 1.0)]) as (v1, v2):
        radio = dep.start_radio(v1.port)
        for v in (v1, v2):  # the interval, set mode and arm, each acked
            wait_until(lambda v=v: v.counters()["acks_sent"] >= 3, 5.0, "three commands acked")
        before, t0 = v1.counters()["positions_sent"], time.monotonic()
        wait_until(lambda: time.monotonic() - t0 >= 1.0, 2.0, "a second of telemetry")
        sent = (v1.counters()["positions_sent"] - before) / (time.monotonic() - t0)
        assert radio.stop() == 0
    assert 3.0 <= sent <= 15.0, sent  # 10 a second; 50 without the request


def test_startup_failure_is_reported_and_no_vehicle_exits_1(deployment: Deployment) -> None:
    """Vehicle 2 does not exist: after the start-up deadline the ready file lists it; with no
    vehicle at all the bridge exits 1."""
    dep = deployment
    with vehicles_on_consecutive_ports([(0.0, 0.0, 1.0)]) as (v1,):
        radio = dep.start_radio(v1.port, expect_ready=[1], extra=("--startup-timeout", "1.0"))
        info = json.loads((dep.tmp / "radio0.ready").read_text())
        assert set(info["failures"]) == {"2"} and info["startup_s"] >= 1.0
        assert v1.offboard.phase is Phase.OFFBOARD
        assert radio.stop() == 0
    values = final_metrics(dep)["values"]
    assert values["link.ready"] == 1 and values["mavlink.setpoints_sent"] > 0

    sets = [f"fleet.name={dep.fleet}", "fleet.n=2", f"vehicles.base_port={v1.port}"]
    argv = [
        "radio",
        "--name",
        "radio0",
        "--connect",
        f"tcp/127.0.0.1:{dep.router_port}",
        "--startup-timeout",
        "0.5",
        "--run-dir",
        str(dep.tmp / "none"),
    ]
    for s in sets:
        argv += ["--set", s]
    child = dep.sup.start("radio-none", argv)
    assert child.wait(15.0) == 1
    assert "no vehicle came up" in child.log_tail()


# --------------------------------------------------------------------------- the socket seam


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def udp_pair() -> Iterator[tuple[socket.socket, socket.socket]]:
    a, b = (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM),
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM),
    )
    try:
        for s in (a, b):
            s.bind(("127.0.0.1", 0))
            s.settimeout(1.0)
        yield a, b
    finally:
        a.close()
        b.close()


def setpoint_frame() -> bytes:
    return codec.Encoder().encode(codec.velocity_target((1.0, 0.0, 0.0)))


def test_transport_udpin_learns_the_peer(udp_pair: tuple[socket.socket, socket.socket]) -> None:
    bridge_sock, vehicle = udp_pair
    bridge_sock.setblocking(False)
    latencies: list[float] = []
    t = Transport(bridge_sock, None, FakeClock(), latencies.append, learn_peer=True)
    t.sendto(setpoint_frame(), ("0.0.0.0", 0))
    assert t.no_peer == 1  # nobody has talked yet
    vehicle.sendto(b"hello", bridge_sock.getsockname())
    wait_until(lambda: select_readable(bridge_sock), 1.0, "datagram at the bridge")
    assert t.recv(65535) == b"hello" and t.peer == vehicle.getsockname()
    frame = setpoint_frame()
    t.tag = 99.5
    t.sendto(frame, ("0.0.0.0", 0))
    assert vehicle.recv(65535) == frame and latencies == [pytest.approx(0.5)]


def test_transport_delay_lines_both_ways(udp_pair: tuple[socket.socket, socket.socket]) -> None:
    bridge_sock, vehicle = udp_pair
    bridge_sock.setblocking(False)
    clock = FakeClock()
    latencies: list[float] = []
    model = LinkModelConfig(delay_s=0.05)
    rng = np.random.default_rng(0)
    t = Transport(
        bridge_sock,
        vehicle.getsockname(),
        clock,
        latencies.append,
        out_line=DelayLine(LinkModel(model, rng)),
        in_line=DelayLine(LinkModel(model, rng)),
    )
    frame = setpoint_frame()
    t.tag = 99.9
    t.sendto(frame, None)  # queued, not sent
    command = codec.Encoder().encode(codec.arm_command(True))
    t.sendto(command, None)  # not a setpoint: no latency sample
    assert t.next_due() == pytest.approx(100.05)
    t.flush(100.04)
    assert not select_readable(vehicle) and latencies == []
    clock.t = 100.05
    t.flush(clock.t)
    assert vehicle.recv(65535) == frame and vehicle.recv(65535) == command
    assert latencies == [pytest.approx(0.15)]
    # Inbound: read from the socket at once, handed to the parser 50 ms later.
    vehicle.sendto(b"telemetry", bridge_sock.getsockname())
    wait_until(lambda: select_readable(bridge_sock), 1.0, "datagram at the bridge")
    with pytest.raises(BlockingIOError):
        t.recv(65535)
    assert not t.input_due(clock.t) and t.next_due() == pytest.approx(100.1)
    clock.t = 100.1
    assert t.input_due(clock.t) and t.recv(65535) == b"telemetry"
    with pytest.raises(BlockingIOError):
        t.recv(65535)


def select_readable(sock: socket.socket) -> bool:
    return bool(select.select([sock], [], [], 0.0)[0])


def test_transport_duplicated_frame_is_one_latency_sample(
    udp_pair: tuple[socket.socket, socket.socket],
) -> None:
    bridge_sock, vehicle = udp_pair
    clock = FakeClock()
    latencies: list[float] = []
    line = DelayLine(
        LinkModel(LinkModelConfig(delay_s=0.01, duplicate_p=1.0), np.random.default_rng(1))
    )
    t = Transport(bridge_sock, vehicle.getsockname(), clock, latencies.append, out_line=line)
    frame = setpoint_frame()
    t.tag = 99.0
    t.sendto(frame, None)
    clock.t = 100.5
    t.flush(clock.t)
    assert vehicle.recv(65535) == frame and vehicle.recv(65535) == frame  # both copies sent
    assert latencies == [pytest.approx(1.5)]


def test_a_burst_of_commands_is_sent_newest_first_and_every_one_accounted_for(
    deployment: Deployment,
) -> None:
    """Commands that wait together in the bridge's inbox: only the newest of each vehicle's
    goes out (the older ones are superseded, never sent), and every command published is
    either sent, dropped as old by the watchdog, or superseded -- exactly once."""
    dep = deployment
    with vehicles_on_consecutive_ports([(0.0, 0.0, 1.0), (3.0, 0.0, 1.0)]) as (v1, _v2):
        radio = dep.start_radio(v1.port)
        burst = 500
        for _ in range(burst - 1):  # back to back: they pile up in the inbox
            dep.command(1, -0.5, 0.0)
        dep.stream({1: (0.5, 0.0)}, duration=0.6)  # the last word, then 20 Hz
        assert v1.state.velocity[0] > 0.3
        dep.command(1, 0.5, 0.0, seq=1)  # and one old one
        published = dep.seq[1] + 1
        wait_until(
            lambda: any(
                m.values.get("commands.dropped_old", 0) >= 1 for m in iter_queue(dep.metrics)
            ),
            5.0,
            "the old command dropped by the watchdog",
        )
        assert radio.stop() == 0

    report = final_metrics(dep)
    dog = report["vehicles"]["1"]["watchdog"]
    superseded = report["values"]["commands.superseded"]
    assert superseded > 0 and dog["dropped_old"] >= 1
    assert dog["accepted"] + dog["dropped_old"] + superseded == published
