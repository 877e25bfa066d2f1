"""A stock MAVSDK client, run as its own process by the tests: the flow of MAVSDK's
``offboard_velocity_ned`` example against a vehicle that sends to ``udpin://HOST:PORT``.

It waits for ``is_global_position_ok and is_home_position_ok``, arms, starts offboard with a
zero setpoint, flies north at ``--speed`` for ``--seconds``, sets zero and waits for the vehicle
to settle, stops offboard and prints one JSON line: the displacement [m; NED] and the health
it saw.  Exit status 0 when it got that far; any MAVSDK error is printed and exits 1.
``python tests/integration/mavsdk_flight.py --port 14540``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
from mavsdk.plugins.telemetry import Telemetry


def wait(cond, timeout: float, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)  # polling a bounded wait


def fly(port: int, speed: float, seconds: float, host: str = "127.0.0.1") -> dict[str, object]:
    mav = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    mav.add_any_connection(f"udpin://{host}:{port}")
    system = mav.first_autopilot(20.0)
    if system is None:
        raise TimeoutError("no autopilot heard within 20 s")
    telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)

    def healthy() -> bool:
        h = telemetry.health()
        return bool(h.is_global_position_ok and h.is_home_position_ok)

    wait(healthy, 20.0, "is_global_position_ok and is_home_position_ok")
    health = telemetry.health()
    action.arm()
    offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    offboard.start()
    p0 = telemetry.position_velocity_ned().position
    offboard.set_velocity_ned(VelocityNedYaw(speed, 0.0, 0.0, 0.0))
    time.sleep(seconds)  # the flight's own duration, not a readiness wait
    offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))

    def settled() -> bool:
        v = telemetry.position_velocity_ned().velocity
        return math.hypot(v.north_m_s, v.east_m_s) < 0.01

    wait(settled, 20.0, "the vehicle to stop")
    p1 = telemetry.position_velocity_ned().position
    offboard.stop()
    action.disarm()
    result = {
        "north_m": p1.north_m - p0.north_m,
        "east_m": p1.east_m - p0.east_m,
        "down_m": p1.down_m - p0.down_m,
        "is_global_position_ok": health.is_global_position_ok,
        "is_home_position_ok": health.is_home_position_ok,
        "is_armable": health.is_armable,
    }
    mav.destroy()
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--speed", type=float, default=0.5)
    p.add_argument("--seconds", type=float, default=3.0)
    args = p.parse_args(argv)
    try:
        print(json.dumps(fly(args.port, args.speed, args.seconds)), flush=True)
    except Exception as exc:
        print(f"mavsdk flight failed: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
