"""``circumnav vehicle``: emulated PX4-like vehicles as their own process, PX4 SITL style.

Each is a :class:`~world.mavlink_vehicle.MavlinkVehicle`, the class the world process hosts,
streaming PX4's onboard message set (or ``--streams normal`` / ``fleet``); ``--url`` and
``--count`` as in docs/VEHICLES.md (vehicle k on PORT + k with system id ``sysid + k``,
``spacing`` metres east of the previous one).  SIGINT/SIGTERM stop it; its counters are printed.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
from collections.abc import Sequence

from deploy.base.session import on_stop_signals
from world.mavlink_vehicle import MavlinkVehicle, run_vehicles
from world.px4_telemetry import STREAMS, Home, stream_rates
from world.vehicle import MODELS, VehicleParams, VehicleState
from world.wind import Wind, WindParams


def build_parser(prog: str = "circumnav vehicle") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=prog,
        description="Emulated PX4-like vehicle(s) on MAVLink 2 over UDP, as PX4 SITL: HEARTBEAT, "
        "SYS_STATUS, EXTENDED_SYS_STATE, HOME_POSITION, ATTITUDE(_QUATERNION), "
        "GLOBAL_POSITION_INT and LOCAL_POSITION_NED at PX4's rates; arming, OFFBOARD, land and "
        "SET_POSITION_TARGET_LOCAL_NED as PX4 takes them (docs/VEHICLES.md).  E.g. "
        "`circumnav vehicle` and a MAVSDK client on udpin://0.0.0.0:14540.",
    )
    p.add_argument(
        "--url",
        default="udpout:127.0.0.1:14540",
        help="udpout:HOST:PORT (send first to a ground station there; default "
        "udpout:127.0.0.1:14540) or udpin:HOST:PORT (bind there and wait)",
    )
    p.add_argument("--model", default="multicopter", choices=MODELS, help="dynamics (multicopter)")
    p.add_argument(
        "--streams", default="onboard", choices=sorted(STREAMS), help="PX4 MAVLink mode (onboard)"
    )
    p.add_argument(
        "--start",
        type=float,
        nargs=3,
        default=(0.0, 0.0, 1.0),
        metavar=("X", "Y", "Z"),
        help="first vehicle's position [m; world ENU: x east, y north, z up] (0 0 1)",
    )
    home = Home()
    for flag, kind, default, text in (
        ("--count", int, 1, "vehicles on consecutive ports (1)"),
        ("--sysid", int, 1, "first MAVLink system id (1)"),
        ("--rate", float, 250.0, "dynamics rate [Hz] (250)"),
        ("--spacing", float, 1.0, "east offset per vehicle [m] (1)"),
        ("--lat", float, home.lat_deg, "home latitude [deg]"),
        ("--lon", float, home.lon_deg, "home longitude [deg]"),
        ("--alt", float, home.alt_m, "home altitude [m AMSL]"),
        ("--wind", float, 0.0, "steady wind [m/s] (multicopter; 0)"),
        ("--wind-dir", float, 0.0, "wind toward [deg ccw from east] (0)"),
        ("--gust", float, 0.0, "gust std per axis [m/s] (0)"),
        ("--gust-tau", float, 2.0, "gust correlation time [s] (2)"),
        ("--seed", int, 0, "gust seed; vehicle k uses [seed, sysid]"),
    ):
        p.add_argument(flag, type=kind, default=default, help=text)
    return p


def parse_url(url: str) -> tuple[str, str, int]:
    """``udpout:HOST:PORT`` or ``udpin:HOST:PORT`` -> (mode, host, port)."""
    parts = url.split(":")
    if len(parts) != 3 or parts[0] not in ("udpout", "udpin") or not parts[2].isdigit():
        raise ValueError(f"--url {url!r}: expected udpout:HOST:PORT or udpin:HOST:PORT")
    port = int(parts[2])
    if not 1 <= port <= 65535:
        raise ValueError(f"--url {url!r}: expected a port in 1..65535")
    return parts[0], parts[1], port


def make_vehicles(args: argparse.Namespace) -> list[MavlinkVehicle]:
    """The vehicles ``args`` describe, bound (on failure those bound are closed)."""
    mode, host, port = parse_url(args.url)
    if not 1 <= args.count <= 255 or not 1 <= args.sysid <= 256 - args.count:
        raise ValueError(f"--count {args.count} from --sysid {args.sysid}: ids must be 1..255")
    if port + args.count - 1 > 65535:
        raise ValueError(f"--count {args.count} from port {port}: ports must be <= 65535")
    params = VehicleParams(model=args.model)
    wind = WindParams(args.wind, math.radians(args.wind_dir), args.gust, args.gust_tau, args.seed)
    streams, home = stream_rates(args.streams), Home(args.lat, args.lon, args.alt)
    local_host = "127.0.0.1" if host in ("127.0.0.1", "localhost") else "0.0.0.0"
    made: list[MavlinkVehicle] = []
    try:
        for k in range(args.count):
            sysid = args.sysid + k
            x, y, z = args.start
            bind = (host, port + k) if mode == "udpin" else (local_host, 0)
            made.append(
                MavlinkVehicle(
                    sysid,
                    bind[1],
                    params,
                    VehicleState((x + k * args.spacing, y, z)),
                    bind[0],
                    streams=streams,
                    peer=(host, port + k) if mode == "udpout" else None,
                    wind=Wind.seeded(wind, sysid) if wind.enabled else None,
                    home=home,
                )
            )
    except BaseException:
        for v in made:
            v.close()
        raise
    return made


def main(args: argparse.Namespace) -> int:
    stop = threading.Event()
    restore = on_stop_signals(stop.set)
    try:
        vehicles = make_vehicles(args)
    except (ValueError, OSError) as exc:
        restore()
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        for v in vehicles:
            to = f" -> {v.peer[0]}:{v.peer[1]}" if v.peer else " (waiting for a ground station)"
            print(
                f"vehicle sysid={v.sysid} {args.model} on udp {v.host}:{v.port}{to}",
                file=sys.stderr,
                flush=True,
            )
        run_vehicles(vehicles, args.rate, stop)
        for v in vehicles:
            print(f"vehicle sysid={v.sysid} stopped: {v.counters()}", file=sys.stderr)
    finally:
        for v in vehicles:
            v.close()
        restore()
    return 0


def run(argv: Sequence[str] | None = None) -> int:
    """``circumnav vehicle ARGS`` (also ``python -m world.vehicle_main``)."""
    return main(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(run(sys.argv[1:]))
