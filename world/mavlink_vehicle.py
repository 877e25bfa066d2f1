"""One emulated PX4-like vehicle behind a real MAVLink 2 UDP endpoint (thin I/O shell).

The logic lives in :mod:`world.offboard` and :mod:`world.vehicle`; frames are made and parsed
by :mod:`radio.mavlink_codec`.  One loop drives it each cycle: :meth:`MavlinkVehicle.poll`,
:meth:`MavlinkVehicle.step`, :meth:`MavlinkVehicle.send_telemetry` (HEARTBEAT 1 Hz,
LOCAL_POSITION_NED 50 Hz or as MAV_CMD_SET_MESSAGE_INTERVAL asks).  Replies go to whoever last
sent a valid packet; junk is counted and dropped.  By hand:
``python -m world.mavlink_vehicle --port 14540 --sysid 1``."""

from __future__ import annotations

import argparse
import math
import select
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from types import FrameType
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from radio.mavlink_codec import (
    IGNORE_ACC,
    IGNORE_POS,
    IGNORE_VEL,
    DatagramParser,
    VehicleEncoder,
    enu_to_ned,
    ned_to_enu,
)
from radio.transport import bind_udp
from world import frames
from world.offboard import (
    Arm,
    Command,
    Disarm,
    Land,
    Latch,
    MavResult,
    OffboardParams,
    OffboardSetpoint,
    OffboardState,
    Phase,
    SetMode,
    SetpointReceived,
    Tick,
    guidance,
    handle,
    tick_due,
    vehicle_setpoint,
)
from world.offboard import LandDetected as _LandDetected
from world.vehicle import (
    IdleSetpoint,
    PositionSetpoint,
    Setpoint,
    VehicleParams,
    VehicleState,
    VelocitySetpoint,
    is_landed,
)
from world.vehicle import step as vehicle_step

UDP_MAX_DATAGRAM = 65535
MAX_DATAGRAMS_PER_POLL = 256

_PVA = IGNORE_POS | IGNORE_VEL | IGNORE_ACC
VELOCITY_ONLY_MASK = IGNORE_POS | IGNORE_ACC  # plus yaw bits, which are not looked at
POSITION_ONLY_MASK = IGNORE_VEL | IGNORE_ACC


def decode_setpoint(msg: Any) -> OffboardSetpoint | None:
    """SET_POSITION_TARGET_LOCAL_NED -> world ENU setpoint, or None if we do not support it."""
    if msg.coordinate_frame != mavlink2.MAV_FRAME_LOCAL_NED:
        return None
    pva = msg.type_mask & _PVA
    if pva == VELOCITY_ONLY_MASK:
        ned = (msg.vx, msg.vy, msg.vz)
    elif pva == POSITION_ONLY_MASK:
        ned = (msg.x, msg.y, msg.z)
    else:
        return None
    if not all(math.isfinite(c) for c in ned):
        return None
    enu = ned_to_enu(ned)
    return VelocitySetpoint(enu) if pva == VELOCITY_ONLY_MASK else PositionSetpoint(enu)


def decode_command(msg: Any, t: float) -> Command | MavResult:
    """COMMAND_LONG -> machine command, or the MAV_RESULT to answer at the boundary (DO_SET_MODE
    needs the custom-mode flag; unknown commands are UNSUPPORTED)."""
    params = (msg.param1, msg.param2, msg.param3)
    if msg.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
        if msg.param1 == 1.0:
            return Arm(t)
        if msg.param1 == 0.0:
            return Disarm(t)
        return MavResult.DENIED
    if msg.command == mavlink2.MAV_CMD_DO_SET_MODE:
        if not all(math.isfinite(p) for p in params):
            return MavResult.DENIED
        base_mode = int(msg.param1)
        if not base_mode & frames.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return MavResult.DENIED
        return SetMode(t, round(msg.param2), round(msg.param3))
    if msg.command == mavlink2.MAV_CMD_NAV_LAND:
        return Land(t)
    return MavResult.UNSUPPORTED


def parse_datagram(data: bytes, parser: DatagramParser | None = None) -> tuple[list[Any], int, int]:
    """Parse one UDP datagram: ``(messages, bad_data_count, unknown_count)``."""
    return (parser or DatagramParser()).parse(data)


_COUNTER_NAMES = (
    "rx_datagrams",  # datagrams read
    "rx_packets",  # valid MAVLink messages decoded
    "bad_data",  # junk: bad prefix, bad CRC, truncated frame, ...
    "unknown_packets",  # well-framed messages of ids outside the common dialect
    "rx_errors",  # socket errors while reading
    "other_sysid",  # messages addressed to another system id, ignored
    "unhandled",  # valid messages of types we do not act on (HEARTBEAT of the GCS, ...)
    "setpoints_rejected",  # SET_POSITION_TARGET_LOCAL_NED with an unsupported frame/mask/value
    "commands",  # COMMAND_LONG addressed to us
    "commands_denied",  # of which acked with a result other than ACCEPTED
    "acks_sent",
    "heartbeats_sent",
    "positions_sent",
    "telemetry_sent",  # heartbeats_sent + positions_sent
    "tx_errors",  # socket errors while sending
)


class MavlinkVehicle:
    """An emulated PX4 vehicle with system id ``sysid`` on UDP ``host:port`` (0: ephemeral);
    times ``t`` [s] on the caller's clock, ``time_boot_ms`` from ``t_boot`` (default: first)."""

    def __init__(
        self,
        sysid: int,
        port: int,
        model_params: VehicleParams,
        initial_state: VehicleState,
        host: str = "127.0.0.1",
        *,
        position_rate_hz: float = 50.0,
        heartbeat_rate_hz: float = 1.0,
        offboard_params: OffboardParams | None = None,
        t_boot: float | None = None,
    ) -> None:
        if not 1 <= sysid <= 255:
            raise ValueError(f"sysid must be in 1..255, got {sysid!r}")
        if not (position_rate_hz > 0 and heartbeat_rate_hz > 0):
            raise ValueError("telemetry rates must be > 0 Hz")
        self.sysid = sysid
        self._params = model_params
        self._offboard_params = offboard_params or OffboardParams()
        self.state = initial_state  # Current kinematic state [world ENU].
        self.offboard = OffboardState()  # Current state of the mode / watchdog machine.
        self._latch: Latch | None = None
        # what step() derived from the machine's state, kept while that state (immutable,
        # compared by identity) stays: the first Tick that can change it, and the setpoint
        self._sm_due: OffboardState | None = None
        self._tick_due = 0.0
        self._sm_guided: OffboardState | None = None
        self._setpoint: Setpoint = IdleSetpoint()
        self._t_boot = t_boot
        self._position_period = self._default_position_period = 1.0 / position_rate_hz
        self._heartbeat_period = 1.0 / heartbeat_rate_hz
        self._next_position: float | None = None
        self._next_heartbeat: float | None = None
        self.peer: tuple[str, int] | None = None
        """Where telemetry goes: the last sender of a valid MAVLink packet."""
        self._counts = dict.fromkeys(_COUNTER_NAMES, 0)
        self._encoder = VehicleEncoder(sysid)
        self._parser = DatagramParser()
        self._sock = bind_udp(host, port)
        self.host, self.port = self._sock.getsockname()[:2]

    def fileno(self) -> int:
        """The socket's descriptor, for ``select()`` over many vehicles."""
        return self._sock.fileno()

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> MavlinkVehicle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def counters(self) -> dict[str, int]:
        """Shell counters plus the machine's (setpoints, watchdog_holds, watchdog_lands)."""
        c = self.offboard.counters
        return {
            **self._counts,
            "setpoints": c.setpoints,
            "watchdog_holds": c.watchdog_holds,
            "watchdog_lands": c.watchdog_lands,
        }

    def poll(self, t: float) -> int:
        """Read and handle every pending datagram at time ``t`` [s]; returns how many."""
        self._boot(t)
        n = 0
        while n < MAX_DATAGRAMS_PER_POLL:
            try:
                data, addr = self._sock.recvfrom(UDP_MAX_DATAGRAM)
            except BlockingIOError:
                break
            except OSError:
                self._counts["rx_errors"] += 1
                break
            n += 1
            self._counts["rx_datagrams"] += 1
            messages, bad, unknown = self._parser.parse(data)
            self._counts["bad_data"] += bad
            self._counts["unknown_packets"] += unknown
            if messages:
                self.peer = (addr[0], addr[1])
            for msg in messages:
                self._counts["rx_packets"] += 1
                self._on_message(msg, t, addr)
        return n

    def step(self, t: float, dt: float) -> None:
        """Run the watchdog at ``t`` [s] and advance the dynamics from ``t`` to ``t + dt``."""
        self._boot(t)
        if self.offboard is not self._sm_due:  # a new state: when can a Tick change it?
            self._sm_due, self._tick_due = (
                self.offboard,
                tick_due(self.offboard, self._offboard_params),
            )
        if t >= self._tick_due:
            self.offboard, _ = handle(self.offboard, Tick(t), self._offboard_params)
        if self.offboard is not self._sm_guided:  # guidance and its setpoint follow the state alone
            self._sm_guided = self.offboard
            self._setpoint, self._latch = vehicle_setpoint(
                guidance(self.offboard), self.state, self._latch
            )
        self.state = vehicle_step(self.state, self._setpoint, dt, self._params)
        if self.offboard.phase is Phase.LANDING and is_landed(self.state):
            self.offboard, _ = handle(self.offboard, _LandDetected(t + dt), self._offboard_params)

    def send_telemetry(self, t: float) -> None:
        """Send HEARTBEAT and LOCAL_POSITION_NED to the peer when due at ``t`` [s]."""
        self._boot(t)
        if self.peer is None:
            return
        if self._next_heartbeat is None or t >= self._next_heartbeat:
            self._next_heartbeat = _next_due(self._next_heartbeat, self._heartbeat_period, t)
            if self._send(self._heartbeat(), self.peer):
                self._counts["heartbeats_sent"] += 1
                self._counts["telemetry_sent"] += 1
        if self._next_position is None or t >= self._next_position:
            self._next_position = _next_due(self._next_position, self._position_period, t)
            if self._send(self._local_position(t), self.peer):
                self._counts["positions_sent"] += 1
                self._counts["telemetry_sent"] += 1

    def _boot(self, t: float) -> None:
        if self._t_boot is None:
            self._t_boot = t

    def _on_message(self, msg: Any, t: float, addr: tuple[str, int]) -> None:
        msg_id = msg.get_msgId()
        if msg_id == mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            if not self._for_us(msg):
                return
            sp = decode_setpoint(msg)
            if sp is None:
                self._counts["setpoints_rejected"] += 1
                return
            self.offboard, _ = handle(self.offboard, SetpointReceived(t, sp), self._offboard_params)
        elif msg_id == mavlink2.MAVLINK_MSG_ID_COMMAND_LONG:
            if not self._for_us(msg):
                return
            self._counts["commands"] += 1
            decoded = (
                self._set_message_interval(msg.param1, msg.param2)
                if msg.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL
                else decode_command(msg, t)
            )
            if isinstance(decoded, MavResult):
                result = decoded
            else:
                self.offboard, ack = handle(self.offboard, decoded, self._offboard_params)
                assert ack is not None
                result = ack
            if result is not MavResult.ACCEPTED:
                self._counts["commands_denied"] += 1
            reply = self._encoder.command_ack(
                msg.command, int(result), msg.get_srcSystem(), msg.get_srcComponent()
            )
            if self._send(reply, addr):
                self._counts["acks_sent"] += 1
        else:
            self._counts["unhandled"] += 1

    def _set_message_interval(self, message_id: float, interval_us: float) -> MavResult:
        """MAV_CMD_SET_MESSAGE_INTERVAL for LOCAL_POSITION_NED (the only message streamed at a
        rate): ``interval_us`` > 0 sets the period, 0 restores the default rate, -1 stops it
        (as PX4 does).  Another message, or another interval: DENIED."""
        if message_id != mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return MavResult.DENIED
        if interval_us == 0.0:
            self._position_period = self._default_position_period
        elif interval_us == -1.0:
            self._position_period = math.inf
        elif math.isfinite(interval_us) and interval_us >= 1.0:
            self._position_period = interval_us * 1e-6
        else:
            return MavResult.DENIED
        # the new rate from the next telemetry turn on (stopped: none)
        self._next_position = None if math.isfinite(self._position_period) else math.inf
        return MavResult.ACCEPTED

    def _for_us(self, msg: Any) -> bool:
        if msg.target_system in (0, self.sysid):
            return True
        self._counts["other_sysid"] += 1
        return False

    def _heartbeat(self) -> bytes:
        main_mode, sub_mode = self.offboard.reported_mode.value
        armed = self.offboard.armed
        return self._encoder.heartbeat(
            frames.encode_base_mode(armed, main_mode),
            frames.encode_custom_mode(main_mode, sub_mode),
            mavlink2.MAV_STATE_ACTIVE if armed else mavlink2.MAV_STATE_STANDBY,
        )

    def _local_position(self, t: float) -> bytes:
        """LOCAL_POSITION_NED of the state now."""
        assert self._t_boot is not None
        time_boot_ms = int(max(0.0, t - self._t_boot) * 1000.0) & 0xFFFFFFFF
        return self._encoder.local_position(
            time_boot_ms,
            enu_to_ned(self.state.position),
            enu_to_ned(self.state.velocity),
        )

    def _send(self, frame: bytes, addr: tuple[str, int]) -> bool:
        """Send one frame (made with this vehicle's next sequence number)."""
        try:
            self._sock.sendto(frame, addr)
        except OSError:
            self._counts["tx_errors"] += 1
            return False
        return True


def _next_due(previous: float | None, period: float, t: float) -> float:
    """Next send time: keep the cadence, but never queue a burst after a stall."""
    nxt = t + period if previous is None else previous + period
    return nxt if nxt > t else t + period


MAX_CATCHUP_STEPS = 50


def run_vehicles(
    vehicles: Sequence[MavlinkVehicle],
    rate_hz: float,
    stop_event: threading.Event,
    clock: Callable[[], float] = time.monotonic,
) -> None:
    """Drive ``vehicles`` at ``rate_hz`` on the wall clock until ``stop_event`` is set; a stall
    beyond ``MAX_CATCHUP_STEPS`` steps is dropped, not replayed."""
    if not rate_hz > 0:
        raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
    dt = 1.0 / rate_hz
    t_step = clock()
    while not stop_event.is_set():
        now = clock()
        if now < t_step:
            readable, _, _ = select.select(list(vehicles), [], [], t_step - now)
            now = clock()
            for v in readable:
                v.poll(now)
            continue
        for v in vehicles:
            v.poll(now)
        steps = 0
        while t_step <= now and steps < MAX_CATCHUP_STEPS:
            for v in vehicles:
                v.step(t_step, dt)
            t_step += dt
            steps += 1
        if t_step <= now:
            t_step = now + dt
        for v in vehicles:
            v.send_telemetry(now)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m world.mavlink_vehicle",
        description="Run one emulated PX4-like vehicle on a MAVLink 2 UDP port (for manual "
        "testing, e.g. with mavproxy.py --master=udpout:127.0.0.1:PORT).",
    )
    p.add_argument("--port", type=int, required=True, help="UDP port to bind")
    p.add_argument("--sysid", type=int, required=True, help="MAVLink system id (1..255)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument(
        "--model",
        default="single_integrator",
        choices=("single_integrator", "second_order"),
        help="vehicle dynamics model",
    )
    p.add_argument("--rate", type=float, default=250.0, help="dynamics rate [Hz] (default 250)")
    p.add_argument("--position-rate", type=float, default=50.0, help="LOCAL_POSITION_NED rate [Hz]")
    p.add_argument(
        "--start",
        type=float,
        nargs=3,
        default=(0.0, 0.0, 1.0),
        metavar=("X", "Y", "Z"),
        help="initial position [m; world ENU: x east, y north, z up] (default 0 0 1)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    x, y, z = args.start
    stop = threading.Event()

    def _stop(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    with MavlinkVehicle(
        args.sysid,
        args.port,
        VehicleParams(model=args.model),
        VehicleState((x, y, z)),
        args.host,
        position_rate_hz=args.position_rate,
    ) as vehicle:
        print(
            f"vehicle sysid={vehicle.sysid} on udp {vehicle.host}:{vehicle.port}", file=sys.stderr
        )
        run_vehicles([vehicle], args.rate, stop)
        print(f"vehicle sysid={vehicle.sysid} stopped: {vehicle.counters()}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
