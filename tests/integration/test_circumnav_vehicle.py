"""``circumnav vehicle`` as a process, PX4 SITL style: real MAVLink 2 bytes over real UDP on
loopback, ports from :mod:`deploy.base.ports`.

The ground station listens (a bound pymavlink-parsed socket, or MAVSDK on ``udpin://``) and
the vehicle sends first, as PX4 SITL sends to 14540.  Each child runs in its own session,
logs to the test's tmp dir and is stopped with SIGINT, then SIGKILL after a bounded wait.
"""

from __future__ import annotations

import collections
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from deploy.base.ports import free_udp_block
from world.px4_telemetry import STREAMS

pytestmark = pytest.mark.integration

MAVSDK_FLIGHT = Path(__file__).with_name("mavsdk_flight.py")


@contextlib.contextmanager
def child(args: list[str], log: Path) -> Iterator[subprocess.Popen[bytes]]:
    """``args`` as a child in a new session logging to ``log``; always stopped."""
    with log.open("wb") as out:
        proc = subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            yield proc
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
                try:
                    proc.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait(timeout=5.0)


def vehicle_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "deploy.cli", "vehicle", *args]


def listen(port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(0.2)
    return sock


def receive(sock: socket.socket, seconds: float, first_deadline: float = 15.0) -> list[Any]:
    """Every message from ``sock`` for ``seconds`` after the first arrives (within
    ``first_deadline`` s, the child's start-up), in order."""
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    got: list[Any] = []
    start = time.monotonic()
    end = None
    while end is None or time.monotonic() < end:
        if end is None and time.monotonic() - start > first_deadline:
            raise AssertionError(f"nothing received within {first_deadline} s")
        try:
            data = sock.recv(65535)
        except TimeoutError:
            continue
        msgs = [
            m for m in mav.parse_buffer(data) or [] if not isinstance(m, mavlink2.MAVLink_bad_data)
        ]
        if msgs and end is None:
            end = time.monotonic() + seconds
        got.extend(msgs)
    return got


def test_sends_heartbeat_first_then_the_px4_onboard_set_at_its_rates(tmp_path: Path) -> None:
    """To a listening ground station: HEARTBEAT first, then PX4's onboard streams at about
    their rates (time-stamped ones from their own time_boot_ms; the others counted over the
    window), SYS_STATUS with GPS present/enabled/healthy and GLOBAL_POSITION_INT at home."""
    port = free_udp_block(1)
    window = 4.0
    with (
        listen(port) as sock,
        child(vehicle_cmd("--url", f"udpout:127.0.0.1:{port}"), tmp_path / "v.log"),
    ):
        msgs = receive(sock, window)
    assert msgs[0].get_type() == "HEARTBEAT"
    assert msgs[0].autopilot == mavlink2.MAV_AUTOPILOT_PX4
    by_type: dict[str, list[Any]] = collections.defaultdict(list)
    for m in msgs:
        by_type[m.get_type()].append(m)
    for name, hz in STREAMS["onboard"].items():
        seen = by_type[name]
        if hasattr(seen[0], "time_boot_ms") and hz >= 5.0:
            span_s = (seen[-1].time_boot_ms - seen[0].time_boot_ms) / 1000.0
            rate = (len(seen) - 1) / span_s
            assert rate == pytest.approx(hz, rel=0.15), (name, rate, hz)
        else:  # HEARTBEAT 1, SYS_STATUS 5, EXTENDED_SYS_STATE 5, HOME_POSITION 0.5 [Hz]
            assert abs(len(seen) - hz * window) <= max(1.5, 0.25 * hz * window), (name, len(seen))
    gps = mavlink2.MAV_SYS_STATUS_SENSOR_GPS
    status = by_type["SYS_STATUS"][-1]
    assert (
        status.onboard_control_sensors_present
        & status.onboard_control_sensors_enabled
        & (status.onboard_control_sensors_health)
        & gps
    )
    pos = by_type["GLOBAL_POSITION_INT"][-1]
    assert (pos.lat, pos.lon, pos.relative_alt) == (473977420, 85455940, 1000)  # 1 m up
    assert by_type["EXTENDED_SYS_STATE"][-1].landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND
    assert "sysid=1 stopped" in (tmp_path / "v.log").read_text()  # SIGINT: a clean stop


def test_count_runs_consecutive_ids_on_consecutive_ports(tmp_path: Path) -> None:
    """``--count 2``: system ids 3 and 4 send to PORT and PORT + 1; SIGINT stops both."""
    port = free_udp_block(2)
    cmd = vehicle_cmd("--url", f"udpout:127.0.0.1:{port}", "--count", "2", "--sysid", "3")
    with listen(port) as a, listen(port + 1) as b, child(cmd, tmp_path / "v.log") as proc:
        first_a, first_b = receive(a, 0.2)[0], receive(b, 0.2)[0]
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=5.0) == 0
    assert first_a.get_type() == first_b.get_type() == "HEARTBEAT"
    assert (first_a.get_srcSystem(), first_b.get_srcSystem()) == (3, 4)
    log = (tmp_path / "v.log").read_text()
    assert "sysid=3 stopped" in log and "sysid=4 stopped" in log


def test_bad_url_is_refused_naming_it(tmp_path: Path) -> None:
    run = subprocess.run(
        vehicle_cmd("--url", "tcp:127.0.0.1:5760"), capture_output=True, text=True, timeout=30
    )
    assert run.returncode == 2
    assert "--url 'tcp:127.0.0.1:5760': expected udpout:HOST:PORT or udpin:HOST:PORT" in run.stderr


def test_mavsdk_waits_for_health_arms_and_flies_offboard(tmp_path: Path) -> None:
    """MAVSDK's offboard example flow: wait for is_global_position_ok and
    is_home_position_ok, arm, start offboard, 0.5 m/s north for 3 s: 1.5 m +- 10 %."""
    pytest.importorskip("mavsdk")
    port = free_udp_block(1)
    flight = [sys.executable, str(MAVSDK_FLIGHT), "--port", str(port)]
    with child(flight, tmp_path / "mavsdk.log") as client:
        with child(vehicle_cmd("--url", f"udpout:127.0.0.1:{port}"), tmp_path / "v.log"):
            assert client.wait(timeout=90.0) == 0, (tmp_path / "mavsdk.log").read_text()[-2000:]
    lines = (tmp_path / "mavsdk.log").read_text().splitlines()
    result = json.loads(next(line for line in lines if line.startswith("{")))
    assert result["is_global_position_ok"] and result["is_home_position_ok"]
    assert result["is_armable"]
    assert result["north_m"] == pytest.approx(1.5, rel=0.10)
    assert abs(result["east_m"]) < 0.05 and abs(result["down_m"]) < 0.05
