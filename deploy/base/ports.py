"""Free loopback ports for tests and benchmarks (one fleet per test, no collisions)."""

from __future__ import annotations

import socket
from collections.abc import Iterable
from typing import NamedTuple


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port the kernel just reported free on 127.0.0.1."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_udp_block(n: int, avoid: Iterable[int] = ()) -> int:
    """A base port with n consecutive free UDP ports (vehicle i uses base + i - 1), none in
    ``avoid`` nor bound by TCP (the config refuses a port number used twice on one host)."""
    avoid = set(avoid)
    for _ in range(200):
        base = free_port(socket.SOCK_DGRAM)
        if base + n > 65535 or avoid.intersection(range(base, base + n)):
            continue
        socks = []
        try:
            for k in range(n):
                for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
                    s = socket.socket(socket.AF_INET, kind)
                    socks.append(s)
                    s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError(f"no block of {n} free UDP ports on 127.0.0.1")


class FleetPorts(NamedTuple):
    """The router's and the cloud link's TCP ports and the vehicles' UDP base of one fleet."""

    router: int
    cloud: int
    base: int

    def overrides(self) -> dict[str, str]:
        """The config overrides that put a fleet on these ports."""
        return {
            "zenoh.router": f'"tcp/127.0.0.1:{self.router}"',
            "cloud.listen": f'"tcp/127.0.0.1:{self.cloud}"',
            "vehicles.base_port": str(self.base),
        }


def fleet_ports(n: int) -> FleetPorts:
    """Disjoint ports for a fleet of n on loopback (the config refuses a number used twice)."""
    router = free_port()
    cloud = free_port()
    while cloud == router:
        cloud = free_port()
    return FleetPorts(router, cloud, free_udp_block(n, avoid=(router, cloud)))


def loopback_overrides(n: int, name: str | None = None) -> dict[str, str]:
    """Config overrides putting a fleet of n on fresh ports with its own key prefix."""
    return {
        "fleet.n": str(n),
        "fleet.name": name or f"t{free_port()}",
        **fleet_ports(n).overrides(),
    }
