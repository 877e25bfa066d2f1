"""``circumnav vehicle``: emulated PX4-like vehicles as their own process, PX4 SITL style.

Each is a :class:`~world.mavlink_vehicle.MavlinkVehicle`, the class the world process hosts
for the fleet's emulated vehicles, here streaming PX4's onboard message set (or ``--streams
normal`` / ``fleet``).  ``--url udpout:HOST:PORT`` (the default, ``udpout:127.0.0.1:14540``):
the vehicle binds a free local port and sends HEARTBEAT first to a ground station listening
on HOST:PORT, as PX4 SITL sends to 14540; ``--url udpin:HOST:PORT``: it binds HOST:PORT and
waits to be spoken to.  ``--count K`` runs K vehicles in one loop, vehicle k (0-based) with
system id ``sysid + k`` on PORT + k (PX4 SITL's multi-vehicle numbering), ``spacing`` metres
east of the previous one.  SIGINT/SIGTERM stop it cleanly; each vehicle's counters are printed.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
from collections.abc import Sequence

from deploy.base.session import on_stop_signals
from world.mavlink_vehicle import MavlinkVehicle, run_vehicles
from world.multicopter import MulticopterParams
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
    p.add_argument("--count", type=int, default=1, help="vehicles on consecutive ports (1)")
    p.add_argument("--sysid", type=int, default=1, help="first MAVLink system id (1)")
    p.add_argument("--model", default="multicopter", choices=MODELS, help="dynamics (multicopter)")
    p.add_argument(
        "--streams", default="onboard", choices=sorted(STREAMS), help="PX4 MAVLink mode (onboard)"
    )
    p.add_argument("--rate", type=float, default=250.0, help="dynamics rate [Hz] (250)")
    p.add_argument(
        "--start",
        type=float,
        nargs=3,
        default=(0.0, 0.0, 1.0),
        metavar=("X", "Y", "Z"),
        help="first vehicle's position [m; world ENU: x east, y north, z up] (0 0 1)",
    )
    p.add_argument("--spacing", type=float, default=1.0, help="east offset per vehicle [m] (1)")
    home = Home()
    p.add_argument("--lat", type=float, default=home.lat_deg, help="home latitude [deg]")
    p.add_argument("--lon", type=float, default=home.lon_deg, help="home longitude [deg]")
    p.add_argument("--alt", type=float, default=home.alt_m, help="home altitude [m AMSL]")
    p.add_argument("--wind", type=float, default=0.0, help="steady wind [m/s] (multicopter; 0)")
    p.add_argument(
        "--wind-dir", type=float, default=0.0, help="wind toward [deg ccw from east] (0)"
    )
    p.add_argument("--gust", type=float, default=0.0, help="gust std per axis [m/s] (0)")
    p.add_argument("--gust-tau", type=float, default=2.0, help="gust correlation time [s] (2)")
    p.add_argument("--seed", type=int, default=0, help="gust seed; vehicle k uses [seed, sysid]")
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
    params = VehicleParams(model=args.model, multicopter=MulticopterParams())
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
