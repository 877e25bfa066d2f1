"""Integration tests of world.mavlink_vehicle: real UDP on loopback, real MAVLink 2 bytes.

A vehicle loop (``run_vehicles``) runs in a background thread; the client is pymavlink's
``mavutil`` over ``udpout``. World frame ENU (x east, y north, z up); wire LOCAL_NED.
Waits are bounded polls on conditions; nothing sleeps for readiness.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from tests.integration.mavlink_client import mavlink2_client
from world.mavlink_vehicle import MavlinkVehicle, run_vehicles
from world.vehicle import VehicleParams, VehicleState

pytestmark = pytest.mark.integration

SYSID = 7
START_ENU = (1.0, 2.0, 0.3)  # [m]; NED (2.0, 1.0, -0.3)
RATE_HZ = 250.0
SETPOINT_HZ = 20.0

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
POSITION_MASK = (
    mavlink2.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
OFFBOARD = (6, 0)
POSCTL = (3, 0)
ARM_DISARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = mavlink2.MAV_CMD_DO_SET_MODE


class Client:
    """A GCS over mavutil that can stream setpoints while it waits for conditions."""

    def __init__(self, conn: Any, sysid: int = SYSID) -> None:
        self.conn = conn
        self.sysid = sysid
        self.stream: tuple[int, tuple[float, float, float]] | None = None  # (mask, NED values)
        self.next_setpoint = 0.0
        self.last_setpoint_sent: float | None = None
        self.acks: list[Any] = []

    def announce(self) -> None:
        self.conn.mav.heartbeat_send(
            mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE
        )

    def stream_velocity_ned(self, v: tuple[float, float, float] | None) -> None:
        self.stream = None if v is None else (VELOCITY_MASK, v)
        self.next_setpoint = 0.0

    def stream_position_ned(self, p: tuple[float, float, float]) -> None:
        self.stream = (POSITION_MASK, p)
        self.next_setpoint = 0.0

    def send_setpoint(self, mask: int, values: tuple[float, float, float], **kw: Any) -> None:
        pos = values if not mask & mavlink2.POSITION_TARGET_TYPEMASK_X_IGNORE else (0, 0, 0)
        vel = values if not mask & mavlink2.POSITION_TARGET_TYPEMASK_VX_IGNORE else (0, 0, 0)
        self.conn.mav.set_position_target_local_ned_send(
            0,
            kw.get("target", self.sysid),
            1,
            kw.get("frame", mavlink2.MAV_FRAME_LOCAL_NED),
            mask,
            *pos,
            *vel,
            0,
            0,
            0,
            0,
            0,
        )

    def pump(self, timeout: float = 0.01) -> Any:
        now = time.monotonic()
        if self.stream is not None and now >= self.next_setpoint:
            self.send_setpoint(*self.stream)
            self.last_setpoint_sent = now
            self.next_setpoint = now + 1.0 / SETPOINT_HZ
        msg = self.conn.recv_match(blocking=True, timeout=timeout)
        if msg is not None and msg.get_type() == "COMMAND_ACK":
            self.acks.append(msg)
        return msg

    def wait_for(self, what: str, pred: Callable[[Any], bool], timeout: float) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.pump()
            if msg is not None and msg.get_srcSystem() == self.sysid and pred(msg):
                return msg
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def wait_type(self, mtype: str, pred: Callable[[Any], bool], timeout: float) -> Any:
        return self.wait_for(mtype, lambda m: m.get_type() == mtype and pred(m), timeout)

    def heartbeat(self, pred: Callable[[Any], bool] = lambda m: True, timeout: float = 3.0) -> Any:
        return self.wait_type("HEARTBEAT", pred, timeout)

    def command(self, command: int, *params: float, target: int | None = None) -> int:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        tgt = self.sysid if target is None else target
        self.conn.mav.command_long_send(tgt, 1, command, 0, *p)
        ack = self.wait_type("COMMAND_ACK", lambda m: m.command == command, 2.0)
        return int(ack.result)

    def set_mode(self, main: int, sub: int = 0) -> int:
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        return self.command(SET_MODE, base, main, sub)


def px4_mode(hb: Any) -> str:
    return mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode)


def armed(hb: Any) -> bool:
    return bool(hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)


def speed(m: Any) -> float:
    return math.sqrt(m.vx**2 + m.vy**2 + m.vz**2)


@pytest.fixture
def make_vehicle() -> Iterator[Callable[..., MavlinkVehicle]]:
    """Factory: start a vehicle loop thread on an ephemeral port; always stopped and closed."""
    with contextlib.ExitStack() as stack:

        def make(params: VehicleParams | None = None) -> MavlinkVehicle:
            vehicle = MavlinkVehicle(SYSID, 0, params or VehicleParams(), VehicleState(START_ENU))
            stack.callback(vehicle.close)
            stop = threading.Event()
            errors: list[BaseException] = []

            def loop() -> None:
                try:
                    run_vehicles([vehicle], RATE_HZ, stop)
                except BaseException as exc:  # surfaced at teardown
                    errors.append(exc)

            thread = threading.Thread(target=loop, name=f"vehicle-{SYSID}", daemon=True)
            thread.start()

            def halt() -> None:
                stop.set()
                thread.join(timeout=5.0)
                assert not thread.is_alive(), "vehicle loop did not stop"
                assert not errors, f"vehicle loop raised {errors!r}"

            stack.callback(halt)
            return vehicle

        yield make


@pytest.fixture
def vehicle(make_vehicle: Callable[..., MavlinkVehicle]) -> MavlinkVehicle:
    return make_vehicle()


@pytest.fixture
def client(vehicle: MavlinkVehicle) -> Iterator[Client]:
    with mavlink2_client(vehicle.port) as conn:
        c = Client(conn)
        c.announce()
        yield c


def wait_until(cond: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(0.005)  # polling interval of a bounded wait, not a readiness sleep
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


# --- tests --------------------------------------------------------------------------------


def test_heartbeat_and_command_results(vehicle: MavlinkVehicle, client: Client) -> None:
    hb = client.heartbeat()
    assert hb.type == mavlink2.MAV_TYPE_QUADROTOR
    assert hb.autopilot == mavlink2.MAV_AUTOPILOT_PX4
    assert not armed(hb) and px4_mode(hb) == "POSCTL"
    assert hb.system_status == mavlink2.MAV_STATE_STANDBY
    assert client.conn.mavlink20()
    pos = client.wait_type("LOCAL_POSITION_NED", lambda m: True, 1.0)
    assert (pos.x, pos.y, pos.z) == pytest.approx((2.0, 1.0, -0.3), abs=1e-6)

    # OFFBOARD without a setpoint stream is refused, like PX4
    assert client.set_mode(*OFFBOARD) == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
    assert client.set_mode(5, 0) == mavlink2.MAV_RESULT_DENIED  # ACRO: not emulated
    assert client.command(mavlink2.MAV_CMD_NAV_TAKEOFF) == mavlink2.MAV_RESULT_UNSUPPORTED
    assert client.command(ARM_DISARM, 2.0) == mavlink2.MAV_RESULT_DENIED
    assert client.set_mode(*POSCTL) == mavlink2.MAV_RESULT_ACCEPTED
    ack = client.acks[-1]
    assert (ack.target_system, ack.target_component) == (255, 190)
    # the vehicle's thread counts an ack just after sending it: wait for the count to land
    wait_until(lambda: vehicle.counters()["acks_sent"] == 5, 2.0, "the fifth ack counted")
    c = vehicle.counters()
    assert c["commands"] == 5 and c["acks_sent"] == 5 and c["commands_denied"] == 4
    assert c["bad_data"] == 0
    assert vehicle.peer == ("127.0.0.1", client.conn.port.getsockname()[1])


def test_set_message_interval_sets_the_local_position_rate(client: Client) -> None:
    """MAV_CMD_SET_MESSAGE_INTERVAL, as on PX4: an interval in µs for LOCAL_POSITION_NED, 0
    back to the default (50 Hz), -1 stops it; a message the vehicle makes but does not stream
    (ATTITUDE) starts at the interval given; one it cannot make is DENIED.  The spacing is
    read from the messages' own time_boot_ms (the vehicle's clock, not the test's)."""

    def spacing_ms(count: int = 6) -> float:
        stamps = [
            client.wait_type("LOCAL_POSITION_NED", lambda m: True, 2.0).time_boot_ms
            for _ in range(count)
        ]
        return statistics.median(b - a for a, b in itertools.pairwise(stamps))

    local_position = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    interval = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL
    assert spacing_ms() == pytest.approx(20.0, abs=1000.0 / RATE_HZ + 1)
    assert client.command(interval, local_position, 100_000.0) == mavlink2.MAV_RESULT_ACCEPTED
    client.wait_type("LOCAL_POSITION_NED", lambda m: True, 2.0)  # one sent before the ack
    assert spacing_ms() == pytest.approx(100.0, abs=1000.0 / RATE_HZ + 1)
    assert client.command(interval, local_position, 0.0) == mavlink2.MAV_RESULT_ACCEPTED
    client.wait_type("LOCAL_POSITION_NED", lambda m: True, 2.0)
    assert spacing_ms() == pytest.approx(20.0, abs=1000.0 / RATE_HZ + 1)
    assert client.command(interval, local_position, -1.0) == mavlink2.MAV_RESULT_ACCEPTED
    with pytest.raises(AssertionError, match="timed out"):  # stopped; heartbeats go on
        client.wait_type("LOCAL_POSITION_NED", lambda m: True, 0.5)
    client.heartbeat()
    attitude = mavlink2.MAVLINK_MSG_ID_ATTITUDE
    with pytest.raises(AssertionError, match="timed out"):  # not streamed by default
        client.wait_type("ATTITUDE", lambda m: True, 0.3)
    assert client.command(interval, attitude, 100_000.0) == mavlink2.MAV_RESULT_ACCEPTED
    att = client.wait_type("ATTITUDE", lambda m: True, 1.0)
    assert (att.roll, att.pitch, att.yaw) == (0.0, 0.0, 0.0)  # a point model flies level
    highres_imu = mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU
    assert client.command(interval, highres_imu, 100_000.0) == mavlink2.MAV_RESULT_DENIED
    assert client.command(interval, local_position, -5.0) == mavlink2.MAV_RESULT_DENIED


def test_request_message_answers_once_after_the_ack(client: Client) -> None:
    """MAV_CMD_REQUEST_MESSAGE (how MAVSDK asks for HOME_POSITION): ACCEPTED, then the message
    once, at the vehicle's home; a message it cannot make (AUTOPILOT_VERSION) is DENIED."""
    client.heartbeat()
    request = mavlink2.MAV_CMD_REQUEST_MESSAGE
    assert client.command(request, mavlink2.MAVLINK_MSG_ID_HOME_POSITION) == (
        mavlink2.MAV_RESULT_ACCEPTED
    )
    home = client.wait_type("HOME_POSITION", lambda m: True, 1.0)
    assert (home.latitude, home.longitude) == (473977420, 85455940)  # PX4 SITL's home
    assert home.altitude == 488000
    status = mavlink2.MAVLINK_MSG_ID_SYS_STATUS
    assert client.command(request, status) == mavlink2.MAV_RESULT_ACCEPTED
    sys_status = client.wait_type("SYS_STATUS", lambda m: True, 1.0)
    gps = mavlink2.MAV_SYS_STATUS_SENSOR_GPS
    assert sys_status.onboard_control_sensors_present & gps
    assert sys_status.onboard_control_sensors_enabled & gps
    assert sys_status.onboard_control_sensors_health & gps
    assert sys_status.onboard_control_sensors_health & mavlink2.MAV_SYS_STATUS_PREARM_CHECK
    version = mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION
    assert client.command(request, version) == mavlink2.MAV_RESULT_DENIED


def test_offboard_flight_then_watchdog_hold_land_disarm(
    vehicle: MavlinkVehicle, client: Client
) -> None:
    client.heartbeat()
    v_enu = (0.5, 0.0, 0.0)  # east 0.5 m/s -> NED (0, 0.5, 0)
    client.stream_velocity_ned((0.0, 0.5, 0.0))
    client.pump()  # the first setpoint goes out before the mode request
    assert client.set_mode(*OFFBOARD) == mavlink2.MAV_RESULT_ACCEPTED
    assert client.command(ARM_DISARM, 1.0) == mavlink2.MAV_RESULT_ACCEPTED
    hb = client.heartbeat(lambda m: armed(m) and px4_mode(m) == "OFFBOARD")
    assert hb.system_status == mavlink2.MAV_STATE_ACTIVE

    # the motion shows in NED: east is NED y; north (NED x) and altitude unchanged
    p0 = client.wait_type("LOCAL_POSITION_NED", lambda m: True, 1.0)
    moved = client.wait_type("LOCAL_POSITION_NED", lambda m: m.y - p0.y >= 0.3, 3.0)
    assert (moved.vx, moved.vy, moved.vz) == pytest.approx((v_enu[1], v_enu[0], 0.0), abs=1e-6)
    assert (moved.x, moved.z) == pytest.approx((2.0, -0.3), abs=1e-6)
    dt_s = (moved.time_boot_ms - p0.time_boot_ms) / 1000.0
    assert moved.y - p0.y == pytest.approx(0.5 * dt_s, abs=0.05)  # time_boot_ms is coherent

    # stop streaming: hold after ~0.5 s, land after ~2 s, disarm on the ground
    client.stream_velocity_ned(None)
    t_last = client.last_setpoint_sent
    assert t_last is not None
    held = client.wait_type("LOCAL_POSITION_NED", lambda m: speed(m) < 1e-6, 2.0)
    t_hold = time.monotonic() - t_last
    assert 0.4 <= t_hold <= 1.5, t_hold
    later = client.wait_type(
        "LOCAL_POSITION_NED", lambda m: m.time_boot_ms >= held.time_boot_ms + 300, 1.0
    )
    assert (later.x, later.y, later.z) == pytest.approx((held.x, held.y, held.z), abs=1e-6)
    assert speed(later) < 1e-6

    descending = client.wait_type("LOCAL_POSITION_NED", lambda m: m.vz > 0.4, 3.0)
    t_land = time.monotonic() - t_last
    assert 1.9 <= t_land <= 3.0, t_land
    assert descending.vz == pytest.approx(0.5, abs=1e-6)  # land speed, NED z down
    assert (descending.x, descending.y) == pytest.approx((held.x, held.y), abs=1e-6)

    hb = client.heartbeat(lambda m: not armed(m), timeout=4.0)
    assert px4_mode(hb) == "LAND"
    ground = client.wait_type("LOCAL_POSITION_NED", lambda m: True, 1.0)
    assert ground.z == pytest.approx(0.0, abs=1e-6) and speed(ground) == 0.0
    c = vehicle.counters()
    assert c["watchdog_holds"] == 1 and c["watchdog_lands"] == 1
    assert c["setpoints"] >= 10 and c["bad_data"] == 0


def test_position_setpoints_and_rejected_setpoints(
    make_vehicle: Callable[..., MavlinkVehicle],
) -> None:
    vehicle = make_vehicle(VehicleParams(model="second_order", kp_pos=1.5))  # overdamped
    with mavlink2_client(vehicle.port) as conn:
        client = Client(conn)
        client.announce()
        client.heartbeat()
        # unsupported: accelerations, body frame, NaN; none of them counts as a setpoint
        client.send_setpoint(0, (1.0, 1.0, 1.0))
        client.send_setpoint(VELOCITY_MASK, (1.0, 0.0, 0.0), frame=mavlink2.MAV_FRAME_BODY_NED)
        client.send_setpoint(VELOCITY_MASK, (math.nan, 0.0, 0.0))
        wait_until(lambda: vehicle.counters()["setpoints_rejected"] == 3, 2.0, "3 rejections")
        assert vehicle.counters()["setpoints"] == 0

        target_ned = (2.5, 1.5, -0.4)  # ENU (1.5, 2.5, 0.4)
        client.stream_position_ned(target_ned)
        client.pump()
        assert client.set_mode(*OFFBOARD) == mavlink2.MAV_RESULT_ACCEPTED
        assert client.command(ARM_DISARM, 1.0) == mavlink2.MAV_RESULT_ACCEPTED
        there = client.wait_type(
            "LOCAL_POSITION_NED",
            lambda m: math.dist((m.x, m.y, m.z), target_ned) < 0.02 and speed(m) < 0.1,
            5.0,
        )
        assert there.time_boot_ms > 0
        assert vehicle.state.position == pytest.approx((1.5, 2.5, 0.4), abs=0.03)
        # land on command while still streaming: landing is not resumed by setpoints
        assert client.command(mavlink2.MAV_CMD_NAV_LAND) == mavlink2.MAV_RESULT_ACCEPTED
        client.heartbeat(lambda m: not armed(m) and px4_mode(m) == "LAND", timeout=4.0)
        assert vehicle.counters()["watchdog_holds"] == 0


def test_garbage_is_counted_and_the_vehicle_keeps_working(
    vehicle: MavlinkVehicle, client: Client
) -> None:
    client.heartbeat()
    rng = np.random.default_rng(20240611)
    n_junk = 40
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk:
        for _ in range(n_junk):
            size = int(rng.integers(1, 300))
            junk.sendto(
                rng.integers(0, 256, size, dtype=np.uint8).tobytes(), (vehicle.host, vehicle.port)
            )
    # from the client's own socket: a truncated frame and a frame with a broken CRC; the valid
    # commands that follow in later datagrams must still be understood
    frame = client.conn.mav.command_long_encode(SYSID, 1, SET_MODE, 0, 1, 3, 0, 0, 0, 0, 0)
    buf = bytearray(frame.pack(client.conn.mav))
    client.conn.write(bytes(buf[:12]))
    broken = bytearray(buf)
    broken[-1] ^= 0xFF
    client.conn.write(bytes(broken))

    def all_junk_counted() -> bool:  # the GCS heartbeat, 40 junk, truncated, broken CRC
        c = vehicle.counters()
        return c["rx_datagrams"] >= n_junk + 3 and c["bad_data"] >= n_junk + 2

    wait_until(all_junk_counted, 3.0, "every junk datagram counted as bad data")
    c = vehicle.counters()
    assert c["commands"] == 0
    assert vehicle.peer == ("127.0.0.1", client.conn.port.getsockname()[1])

    assert client.set_mode(*POSCTL) == mavlink2.MAV_RESULT_ACCEPTED
    assert client.command(ARM_DISARM, 1.0) == mavlink2.MAV_RESULT_ACCEPTED
    client.heartbeat(lambda m: armed(m))
    assert vehicle.counters()["tx_errors"] == 0


def test_messages_for_other_systems_are_ignored(vehicle: MavlinkVehicle, client: Client) -> None:
    client.heartbeat()
    client.conn.mav.command_long_send(SYSID + 1, 1, ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    client.send_setpoint(VELOCITY_MASK, (0.0, 1.0, 0.0), target=SYSID + 1)
    # a later command to us (here as a broadcast, target 0) is answered; acks come in order
    assert client.command(SET_MODE, 1, 3, 0, target=0) == mavlink2.MAV_RESULT_ACCEPTED
    assert [a.command for a in client.acks] == [SET_MODE]
    c = vehicle.counters()
    assert c["other_sysid"] == 2 and c["setpoints"] == 0 and c["commands"] == 1
    assert not vehicle.offboard.armed


def test_entry_point_process(tmp_path: Any) -> None:
    """``python -m world.vehicle_main --url udpin:...`` (the ``circumnav vehicle`` command
    line) waits for a ground station, serves MAVLink and stops cleanly on SIGINT."""
    help_run = subprocess.run(
        [sys.executable, "-m", "world.vehicle_main", "--help"],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert help_run.returncode == 0 and "--sysid" in help_run.stdout and "udpin" in help_run.stdout

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    log = (tmp_path / "vehicle.log").open("w")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "world.vehicle_main",
            "--url",
            f"udpin:127.0.0.1:{port}",
            "--sysid",
            "9",
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        with mavlink2_client(port) as conn:
            client = Client(conn, sysid=9)
            deadline = time.monotonic() + 10.0
            hb = None
            while hb is None and time.monotonic() < deadline:
                client.announce()  # repeated until the child has bound its port
                with contextlib.suppress(AssertionError):
                    hb = client.heartbeat(timeout=0.2)
            assert hb is not None, "no HEARTBEAT from the child process"
            assert hb.autopilot == mavlink2.MAV_AUTOPILOT_PX4
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=5.0) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=3.0)
        log.close()
    assert "stopped" in (tmp_path / "vehicle.log").read_text()
